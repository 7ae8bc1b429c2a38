"""Confidence radii of a Gaussian position error: the 95 % circle and sphere behind ``eph``/``sep``.

gpsd's ``eph`` is the radius of a horizontal circle and ``sep`` the radius of a sphere that are
meant to hold the fix with about 95 % probability. From a filter covariance the exact radius is
the ``p`` quantile of ``|x|`` for ``x ~ N(0, C)``, which depends only on the eigenvalues of ``C``
(the principal variances, m^2). It is *not* ``1.96 * sqrt(trace C)``: for a circular 2-D error
of 1-sigma ``s`` per axis the 95 % radius is ``s * sqrt(-2 ln 0.05) = 2.4477 s``.

The probabilities are evaluated by quadrature (numpy only, no scipy on the daemon's path):

* 2-D, principal variances ``a >= b``: condition on the major axis, ``x_a = r sin t``, and
  integrate ``N(r sin t; 0, a) * P(|x_b| <= r cos t) * r cos t`` over ``t`` in
  ``(-pi/2, pi/2)`` (Gauss-Legendre); the substitution removes the square-root endpoint
  singularity and stays accurate as ``b -> 0`` (the 1-D limit).
* 3-D: the same with the 2-D probability of the remaining radius ``r cos t`` inside.

The radius is then the root of ``P(r) = p`` (bracketed Illinois iteration). That costs about a
millisecond, too much for every published epoch, so for the 95 % level that TPV uses the radius
is read from Chebyshev interpolants of the scale-free shape functions, built from the quadrature
on first use: ``r = sqrt(a) * g2(b/a)`` (24 nodes, relative error below 1e-7) and
``r = sqrt(a) * g3(b/a, c/b)`` for ``a >= b >= c`` (12 x 12 nodes, below 1e-5, i.e. well under
a millimetre for metre-level radii). Other probabilities use the quadrature directly.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt
from numpy.polynomial import chebyshev

from markovgps.core.errors import ModelError

PROBABILITY_95 = 0.95
_CIRCLE_NODES = 24
_SPHERE_NODES = 12
_T_NODES = 48  # Gauss-Legendre nodes over t in (-pi/2, pi/2), per conditioned axis

_GL_X, _GL_W = np.polynomial.legendre.leggauss(_T_NODES)
_T = _GL_X * (math.pi / 2.0)
_T_W = _GL_W * (math.pi / 2.0)
_SIN_T = np.sin(_T)
_COS_T = np.cos(_T)


def principal_variances_en(
    var_e_m2: float, var_n_m2: float, cov_en_m2: float
) -> tuple[float, float]:
    """Eigenvalues (major, minor), m^2, of the horizontal covariance [[ee, en], [en, nn]]."""
    mean = 0.5 * (var_e_m2 + var_n_m2)
    half_diff = 0.5 * (var_e_m2 - var_n_m2)
    root = math.hypot(half_diff, cov_en_m2)
    return mean + root, max(mean - root, 0.0)


def _erf(x: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """erf for x >= 0 (Abramowitz and Stegun 7.1.26, absolute error below 1.5e-7)."""
    t = 1.0 / (1.0 + 0.3275911 * x)
    poly = t * (
        0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429)))
    )
    result: npt.NDArray[np.float64] = 1.0 - poly * np.exp(-x * x)
    return result


def _prob_1d(radius_m: npt.NDArray[np.float64], var_m2: float) -> npt.NDArray[np.float64]:
    """P(|x| <= radius) for x ~ N(0, var); var 0 gives 1."""
    if var_m2 == 0.0:
        return np.ones_like(radius_m)
    return _erf(radius_m / math.sqrt(2.0 * var_m2))


def _prob_2d(
    radius_m: npt.NDArray[np.float64], var_a_m2: float, var_b_m2: float
) -> npt.NDArray[np.float64]:
    """P(|x| <= radius) for x ~ N(0, diag(a, b)), a >= b > 0, vectorised over ``radius_m``.

    Conditions on the major axis: ``x_a = r sin t``, the minor axis then has ``r cos t``.
    """
    r = np.asarray(radius_m, dtype=np.float64)[..., np.newaxis]
    # Far beyond the major sigma the probability is 1 within exp(-r^2 / 2a) < 1e-13, and the
    # quadrature could not resolve the narrow density there.
    far = r[..., 0] ** 2 > 60.0 * var_a_m2
    r = np.where(far[..., np.newaxis], 0.0, r)
    along = r * _SIN_T
    across = r * _COS_T
    density = np.exp(-0.5 * along * along / var_a_m2) / math.sqrt(2.0 * math.pi * var_a_m2)
    inside = np.sum(_T_W * density * _prob_1d(across, var_b_m2) * across, axis=-1)
    result: npt.NDArray[np.float64] = np.where(far, 1.0, inside)
    return result


def _prob_3d(radius_m: float, variances_m2: Sequence[float]) -> float:
    """P(|x| <= radius) for x ~ N(0, diag(variances)), three principal variances, largest > 0."""
    var_a, var_b, var_c = sorted(variances_m2, reverse=True)
    along = radius_m * _SIN_T
    across = radius_m * _COS_T
    density = np.exp(-0.5 * along * along / var_a) / math.sqrt(2.0 * math.pi * var_a)
    inner = _prob_2d(across, var_b, var_c) if var_b > 0.0 else np.ones_like(across)
    return float(np.sum(_T_W * density * inner * across))


def _solve_increasing(prob: Callable[[float], float], target: float, lo: float, hi: float) -> float:
    """Root of the increasing ``prob(r) = target`` in [lo, hi] (Illinois regula falsi).

    The bracket is widened when it does not hold the root.
    """
    f_lo = prob(lo) - target
    while f_lo > 0.0:
        hi, lo = lo, 0.5 * lo
        f_lo = prob(lo) - target
    f_hi = prob(hi) - target
    while f_hi < 0.0:
        lo, f_lo = hi, f_hi
        hi *= 2.0
        f_hi = prob(hi) - target
    side = 0
    mid = hi
    for _ in range(60):
        mid = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        f_mid = prob(mid) - target
        if abs(f_mid) < 1e-10 or (hi - lo) < 1e-10 * hi:
            break
        if f_mid < 0.0:
            lo, f_lo = mid, f_mid
            if side == -1:
                f_hi *= 0.5
            side = -1
        else:
            hi, f_hi = mid, f_mid
            if side == 1:
                f_lo *= 0.5
            side = 1
    return mid


def _check(probability: float, variances_m2: Sequence[float]) -> None:
    if not 0.0 < probability < 1.0:
        raise ModelError(f"probability must lie in (0, 1), got {probability}")
    for v in variances_m2:
        if not 0.0 <= v < math.inf:  # NaN fails too
            raise ModelError(f"variances must be finite and >= 0, got {tuple(variances_m2)}")


def circle_radius_exact_m(
    var_major_m2: float, var_minor_m2: float, probability: float = PROBABILITY_95
) -> float:
    """Radius (m) of the origin-centred circle holding ``probability`` of N(0, diag(a, b)).

    Solved by quadrature and root finding (about a millisecond); ``var_major_m2`` and
    ``var_minor_m2`` are the principal variances (either order). Both zero gives 0.
    """
    _check(probability, (var_major_m2, var_minor_m2))
    var_a, var_b = max(var_major_m2, var_minor_m2), min(var_major_m2, var_minor_m2)
    if var_a == 0.0:
        return 0.0
    # The circular case with the major variance bounds the radius from above, the 1-D case
    # (minor variance 0) from below, about 0.8 times as large for p = 0.95.
    r_circular = math.sqrt(-2.0 * var_a * math.log1p(-probability))
    return _solve_increasing(
        lambda r: float(_prob_2d(np.asarray(r), var_a, var_b)),
        probability,
        0.75 * r_circular,
        r_circular,
    )


def sphere_radius_exact_m(
    variances_m2: Sequence[float], probability: float = PROBABILITY_95
) -> float:
    """Radius (m) of the origin-centred sphere holding ``probability`` of N(0, diag(variances)).

    ``variances_m2`` are the three principal variances (m^2), any order. Quadrature and root
    finding (a few milliseconds).
    """
    if len(variances_m2) != 3:
        raise ModelError(f"sphere radius needs three variances, got {len(variances_m2)}")
    _check(probability, variances_m2)
    var_max = max(variances_m2)
    if var_max == 0.0:
        return 0.0
    # Variances far below the largest contribute nothing the quadrature could resolve.
    floored = [v if v > 1e-12 * var_max else 0.0 for v in variances_m2]
    r_circular = math.sqrt(-2.0 * var_max * math.log1p(-probability))
    return _solve_increasing(
        lambda r: _prob_3d(r, floored), probability, 0.75 * r_circular, 1.3 * r_circular
    )


def _chebyshev_nodes(count: int) -> npt.NDArray[np.float64]:
    """Chebyshev points of the first kind on [0, 1]."""
    nodes: npt.NDArray[np.float64] = 0.5 - 0.5 * np.cos(np.pi * (np.arange(count) + 0.5) / count)
    return nodes


@functools.cache
def _circle_shape_coefficients() -> npt.NDArray[np.float64]:
    """Chebyshev coefficients of g2(b/a) = 95 % radius for variances (1, b/a)."""
    ratios = _chebyshev_nodes(_CIRCLE_NODES)
    shape = [circle_radius_exact_m(1.0, float(ratio)) for ratio in ratios]
    coefficients = chebyshev.chebfit(2.0 * ratios - 1.0, shape, _CIRCLE_NODES - 1)
    return np.asarray(coefficients, dtype=np.float64)


@functools.cache
def _sphere_shape_coefficients() -> npt.NDArray[np.float64]:
    """2-D Chebyshev coefficients of g3(u, v) = 95 % radius for variances (1, u, u v)."""
    ratios = _chebyshev_nodes(_SPHERE_NODES)
    shape = np.array(
        [[sphere_radius_exact_m((1.0, float(u), float(u * v))) for v in ratios] for u in ratios]
    )
    vander = chebyshev.chebvander(2.0 * ratios - 1.0, _SPHERE_NODES - 1)
    coefficients = np.linalg.solve(vander, np.linalg.solve(vander, shape).T).T
    return np.asarray(coefficients, dtype=np.float64)


def circle_radius_m(
    var_major_m2: float, var_minor_m2: float, probability: float = PROBABILITY_95
) -> float:
    """Radius (m) of the origin-centred circle holding ``probability`` of N(0, diag(a, b)).

    ``var_major_m2``/``var_minor_m2`` are the principal variances, m^2 (either order). At
    95 % the interpolant is used (module docstring), otherwise :func:`circle_radius_exact_m`.
    """
    if probability != PROBABILITY_95:
        return circle_radius_exact_m(var_major_m2, var_minor_m2, probability)
    _check(probability, (var_major_m2, var_minor_m2))
    var_a, var_b = max(var_major_m2, var_minor_m2), min(var_major_m2, var_minor_m2)
    if var_a == 0.0:
        return 0.0
    shape = _clenshaw(2.0 * var_b / var_a - 1.0, _circle_coefficient_list())
    return math.sqrt(var_a) * shape


def sphere_radius_m(variances_m2: Sequence[float], probability: float = PROBABILITY_95) -> float:
    """Radius (m) of the origin-centred sphere holding ``probability`` of N(0, diag(variances)).

    ``variances_m2`` are the three principal variances (m^2), any order. At 95 % the
    interpolant is used (module docstring), otherwise :func:`sphere_radius_exact_m`.
    """
    if probability != PROBABILITY_95:
        return sphere_radius_exact_m(variances_m2, probability)
    if len(variances_m2) != 3:
        raise ModelError(f"sphere radius needs three variances, got {len(variances_m2)}")
    _check(probability, variances_m2)
    var_a, var_b, var_c = sorted(variances_m2, reverse=True)
    if var_a == 0.0:
        return 0.0
    u = var_b / var_a
    v = var_c / var_b if var_b > 0.0 else 0.0
    x, y = 2.0 * u - 1.0, 2.0 * v - 1.0
    # sum_ij c_ij T_i(x) T_j(y): a Clenshaw sum in y per row, then one in x (plain floats:
    # numpy's products cost less hot but more when its code is out of the cache, as it is
    # at 10 Hz)
    rows = [_clenshaw(y, row) for row in _sphere_coefficient_lists()]
    return math.sqrt(var_a) * _clenshaw(x, rows)


def _clenshaw(x: float, coefficients: Sequence[float]) -> float:
    """sum_k c_k T_k(x) by Clenshaw's recurrence, in plain floats (numpy's chebval costs
    more in call overhead than the whole sum at this size)."""
    b1 = b2 = 0.0
    for c in reversed(coefficients[1:]):
        b1, b2 = 2.0 * x * b1 - b2 + c, b1
    return x * b1 - b2 + coefficients[0]


@functools.cache
def _circle_coefficient_list() -> tuple[float, ...]:
    return tuple(float(c) for c in _circle_shape_coefficients())


@functools.cache
def _sphere_coefficient_lists() -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(c) for c in row) for row in _sphere_shape_coefficients())


def warm_up() -> None:
    """Build the interpolation tables now (about 0.1 s) rather than at the first fix."""
    _circle_coefficient_list()
    _sphere_coefficient_lists()
