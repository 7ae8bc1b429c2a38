"""Autoregressive order selection for one axis of a static session's error series.

AR(n) models, n = 1..n_max, are fitted by least squares on one lagged design matrix (a single
QR factorisation, done in blocks of rows, gives every order's residual sum of squares and
coefficients). Yule-Walker is deliberately not offered: the error process sits so close to a
unit root that the taper of the biased sample autocorrelation, (1 - k/N) R(k), is of the
order of the one-step prediction error itself, and the Yule-Walker residual variance comes
out wrong by orders of magnitude.

Missing samples: a row of the design matrix (y_t and its n_max predecessors) is used only when
all n_max + 1 samples are present, so every order is fitted on the same contiguous stretches and
the criteria of different orders compare like with like.

Criteria, with N the number of rows, RSS(n) the residual sum of squares and
sigma^2(n) = RSS(n) / N (the maximum-likelihood residual variance, m^2):

    FPE(n) = sigma^2(n) (N + n) / (N - n)            (Akaike's final prediction error)
    AIC(n) = N ln sigma^2(n) + 2 n

Order 0 is the zero predictor: sigma^2(0) = FPE(0) = the mean square of the series.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .errors import ModelError, TooShortError

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Default threshold of :func:`fpe_knee`: a step that lowers ln FPE by more than this
#: (about 10 %) counts as a sharp fall.
KNEE_LOG_DROP = 0.1


@dataclass(frozen=True, slots=True)
class ArOrderFit:
    """One AR(n) least-squares fit: y_t = sum_i coeffs[i] y_(t-1-i) + e_t."""

    order: int
    coeffs: tuple[float, ...]  # a_1 .. a_n, dimensionless
    residual_var_m2: float  # sigma^2(n) = RSS / N
    fpe_m2: float
    aic: float


@dataclass(frozen=True, slots=True)
class ArScan:
    """AR fits of orders 1..n_max on the same N rows, plus the order-0 reference."""

    fits: tuple[ArOrderFit, ...]
    rows: int  # N, the number of complete windows used
    mean_square_m2: float  # sigma^2(0) = FPE(0) over the same rows

    def fit(self, order: int) -> ArOrderFit:
        """The fit of the given order (1..n_max)."""
        return self.fits[order - 1]

    @property
    def fpe_m2(self) -> FloatArray:
        """FPE(1..n_max), m^2."""
        return np.array([f.fpe_m2 for f in self.fits])

    @property
    def aic(self) -> FloatArray:
        """AIC(1..n_max)."""
        return np.array([f.aic for f in self.fits])

    @property
    def residual_var_m2(self) -> FloatArray:
        """sigma^2(1..n_max), m^2."""
        return np.array([f.residual_var_m2 for f in self.fits])


#: Rows of the lagged design matrix factorised at a time (bounds memory on long sessions).
QR_BLOCK_ROWS = 1 << 16


def _triangular_factor(y: FloatArray, valid: BoolArray, max_order: int) -> tuple[FloatArray, int]:
    """R of the QR factorisation of the lagged design matrix, and its number of rows.

    Rows are [y_(t-1), ..., y_(t-n_max), y_t] for every t whose whole window is present;
    they are built and folded into R block by block (R = qr([R; block])), so memory stays at
    one block whatever the session length.
    """
    width = max_order + 1
    windows = np.lib.stride_tricks.sliding_window_view(y, width)
    complete = np.flatnonzero(np.lib.stride_tricks.sliding_window_view(valid, width).all(axis=1))
    r = np.zeros((0, width))
    for start in range(0, complete.size, QR_BLOCK_ROWS):
        w = windows[complete[start : start + QR_BLOCK_ROWS]]
        # Window columns run y_(t-n_max) .. y_t; reorder to lags 1..n_max, then y_t last.
        block = np.concatenate([w[:, -2::-1], w[:, -1:]], axis=1)
        r = np.asarray(np.linalg.qr(np.vstack([r, block]), mode="r"), dtype=np.float64)
    return r, int(complete.size)


def fit_ar_orders(y: FloatArray, valid: BoolArray | None = None, max_order: int = 20) -> ArScan:
    """Least-squares AR fits of orders 1..max_order to the (zero-mean) series ``y`` (m).

    ``y`` has shape (M,) on a regular time grid; ``valid`` (M,) marks the samples present
    (values at invalid samples are ignored). No mean is fitted: ``y`` is the error about the
    reference position. Raises ModelError when fewer than 10 * (max_order + 1) complete
    windows exist.
    """
    if max_order < 1:
        raise ModelError(f"max_order must be at least 1, got {max_order}")
    y = np.asarray(y, dtype=np.float64)
    ok = np.isfinite(y) if valid is None else np.asarray(valid, dtype=bool) & np.isfinite(y)
    y = np.where(ok, y, 0.0)
    if y.size <= max_order:
        raise TooShortError(
            f"series of {y.size} samples is too short for AR({max_order})", max_order
        )
    r, n_rows = _triangular_factor(y, ok, max_order)
    if n_rows < 10 * (max_order + 1):
        raise TooShortError(
            f"only {n_rows} complete windows of {max_order + 1} samples; need "
            f"{10 * (max_order + 1)} for AR fits up to order {max_order}",
            max_order,
        )
    last = r[:, -1]
    # RSS of y_t on the first n lag columns = sum of squares of last[n:] (Q-coordinates).
    tail = np.cumsum(last[::-1] ** 2)[::-1]
    fits = []
    for n in range(1, max_order + 1):
        rss = float(tail[n]) if n < last.size else 0.0
        sigma2 = rss / n_rows
        coeffs = np.linalg.solve(r[:n, :n], last[:n]) if n > 0 else np.zeros(0)
        fits.append(
            ArOrderFit(
                order=n,
                coeffs=tuple(float(c) for c in coeffs),
                residual_var_m2=sigma2,
                fpe_m2=sigma2 * (n_rows + n) / (n_rows - n),
                aic=n_rows * float(np.log(sigma2)) + 2.0 * n,
            )
        )
    return ArScan(fits=tuple(fits), rows=n_rows, mean_square_m2=float(tail[0]) / n_rows)


def fpe_knee(scan: ArScan, log_drop: float = KNEE_LOG_DROP) -> int:
    """The FPE knee: the highest order n whose step from n - 1 lowers ln FPE by > ``log_drop``.

    Precisely: with FPE(0) the series' mean square, the knee is the largest n in
    1..n_max with ln FPE(n - 1) - ln FPE(n) > log_drop (default 0.1, a fall of about 10 %);
    every order beyond the knee improves the prediction error by less than that. Order 1
    always qualifies for an error process (its FPE is far below the variance); if none does,
    the answer is 1.
    """
    fpe = np.concatenate([[scan.mean_square_m2], scan.fpe_m2])
    drops = -np.diff(np.log(fpe))
    sharp = np.flatnonzero(drops > log_drop)
    return int(sharp[-1]) + 1 if sharp.size else 1


def aic_min_order(scan: ArScan) -> int:
    """The order (1..n_max) with the smallest AIC."""
    return int(np.argmin(scan.aic)) + 1


def ar_poles(coeffs: tuple[float, ...] | FloatArray) -> npt.NDArray[np.complex128]:
    """Poles of 1 - a_1 z^-1 - ... - a_n z^-n, sorted by decreasing modulus (then angle)."""
    poles = np.roots(np.concatenate([[1.0], -np.asarray(coeffs, dtype=np.float64)]))
    poles = np.asarray(poles, dtype=np.complex128)
    order = np.lexsort((np.angle(poles), -np.abs(poles)))
    return poles[order]


def dominant_pair(poles: npt.NDArray[np.complex128]) -> npt.NDArray[np.complex128]:
    """The dominant pole pair: the pole of largest modulus and its partner.

    A complex dominant pole is paired with its conjugate (non-negative imaginary part first);
    a real one with the pole nearest to it in the complex plane.
    """
    if poles.size < 2:
        raise ModelError("a dominant pair needs at least two poles")
    top = poles[np.argsort(-np.abs(poles), kind="stable")]
    first = complex(top[0])
    if first.imag != 0.0:
        pair = [complex(first.real, abs(first.imag)), complex(first.real, -abs(first.imag))]
    else:
        rest = top[1:]
        pair = [first, complex(rest[int(np.argmin(np.abs(rest - first)))])]
    return np.asarray(pair, dtype=np.complex128)
