"""The covariance recursion on its own: one exact step, and its closed forms.

:func:`joseph_covariance` is the one Joseph-form update (the online step, the gain
schedules, the batch path and the studies use it); :func:`covariance_step` one exact step,
for gain schedules and the batch path's irregular epochs; :func:`epoch_spans` the one walk
over a session's epochs that finds the runs of identical epochs. Two closed forms: over a
whole run at once (below), and at a single epoch count for any model by doubling
(:func:`riccati_position_var`, which the self-calibration's swap decisions use).

The gains of a Kalman filter depend only on dt, R and which rows are
measured, not on the data. Over a run of epochs with the same (dt, R, all
rows measured) the covariance follows the Riccati recursion of MODEL.md
section 5 with constant matrices, and that recursion has a closed form
(Vaughan 1970): with C = H^T R^-1 H and

    M = [[Phi + Q Phi^-T C,  Q Phi^-T],
         [Phi^-T C,          Phi^-T  ]]          (2n x 2n, per axis)

[X(j); Y(j)] = M^j [P(0|-1); I] gives P(j|j-1) = X(j) Y(j)^-1 and
P(j|j) = X(j) (Y(j) + C X(j))^-1. M's eigenvalues are the filter's n
closed-loop poles (inside the unit circle) and their reciprocals. On its
eigenvectors V = [V_s V_u], with G = c_s c_u^-1 from c = V^-1 [P(0|-1); I],

    X(j) ~ V_s1 E(j) + V_u1,   Y(j) ~ V_s2 E(j) + V_u2,
    E(j)[a, b] = lambda_s,a^j G[a, b] lambda_u,b^-j          (decays to 0)

(~: both multiplied on the right by the same matrix, which P does not
see), so the exact time-varying gains of a whole run are a handful of
vectorised array operations instead of a step per epoch, and E = 0 gives
the steady state (the DARE solution) directly.

:class:`AxisRiccati` holds that solution for one axis; it checks itself against exact
steps and is None where it does not apply (a pole on the unit circle, say a constant
position with no process noise). numpy and BLAS only: the daemon imports it.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.blas import dgemm as _dgemm
from scipy.linalg.lapack import dposv as _dposv

from .design import AxisDesign, BankDesign, VelocityModel
from .errors import ModelError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
InexactArray = NDArray[Any]  # float64 where every eigenvalue of M is real, else complex128

#: Sampling interval of the search for the epoch at which the covariance has settled.
_SETTLE_STRIDE = 256
#: Above this condition number an eigenvector basis is not trusted.
_MAX_CONDITION = 1e8
#: The closed form must agree with exact steps to this relative tolerance.
_CHECK_RTOL = 1e-8


def joseph_covariance(
    P_pred: FloatArray, KT: FloatArray, HP: FloatArray, H: FloatArray, RKT: FloatArray
) -> FloatArray:
    """The Joseph-form update of the covariance, the one used everywhere:

        P = (I - K H) P_pred (I - K H)^T + K R K^T,

    multiplied out so that it needs three products: A = (I - K H) P_pred = P_pred - K (H
    P_pred), then P = A - A H^T K^T + K R K^T = A + (R K^T - H A^T)^T K^T. It is the same
    expression for any K (no use is made of K being optimal), so it keeps the Joseph form's
    first-order insensitivity to errors in K.

    ``P_pred`` (N, N), ``KT`` = K^T (m, N), ``HP`` = H P_pred (m, N), ``H`` (m, N) and
    ``RKT`` = R K^T (m, N); Fortran-ordered 2-D arrays go through BLAS directly (the
    online step), stacks (..., N, N) through numpy's batched products (the studies).
    """
    if P_pred.ndim == 2:
        A = _dgemm(-1.0, KT, HP, 1.0, P_pred, 1)  # c = P_pred is copied, not written
        inner = _dgemm(-1.0, H, A, 1.0, RKT, 0, 1, 1)  # R K^T - H A^T, in RKT's buffer
        return np.asarray(_dgemm(1.0, inner, KT, 1.0, A, 1, 0, 1))  # inner^T K^T + A
    A = P_pred - np.swapaxes(KT, -1, -2) @ HP
    return np.asarray(A + np.swapaxes(RKT - H @ np.swapaxes(A, -1, -2), -1, -2) @ KT)


def covariance_step(
    phi: FloatArray, q: FloatArray, P: FloatArray, H: FloatArray, r: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One step of the covariance recursion alone: (K, P_pred, P_filt).

    The Riccati part of :meth:`~markovgps.core.kalman.KalmanBank.step` (Joseph form), for gain
    schedules and the batch path; ``H`` with zero rows for absent measurements
    and their placeholder variances in ``r``. Direct BLAS calls, as in
    :meth:`~markovgps.core.kalman.KalmanBank.step`: at this size a call's overhead is the cost (and
    positional arguments: keywords cost the f2py wrappers about 0.4 us a call).
    """
    P_pred = _dgemm(1.0, _dgemm(1.0, phi, P), phi, 1.0, q, 0, 1)  # beta, c, trans_a, trans_b
    HP = _dgemm(1.0, H, P_pred)  # = (P_pred H^T)^T
    S = _dgemm(1.0, HP, H, 0.0, None, 0, 1)
    S.ravel(order="K")[:: S.shape[0] + 1] += r  # the diagonal, through a view in memory order
    _, KT, info = _dposv(S, HP, 1, 1)  # lower, overwrite_a
    if info != 0:
        raise ModelError(f"innovation covariance is not positive definite (dposv info={info})")
    P_filt = joseph_covariance(P_pred, KT, HP, H, np.asfortranarray(KT * r[:, None]))
    P_filt += P_filt.T
    P_filt *= 0.5
    return KT.T, P_pred, P_filt


@functools.lru_cache(maxsize=8)
def _eye_f(n: int) -> FloatArray:
    """A read-only n x n identity in Fortran order."""
    eye = np.eye(n, order="F")
    eye.setflags(write=False)
    return eye


@dataclass(frozen=True)
class AxisRiccati:
    """The closed-form covariance of one axis over a run (module docstring).

    ``lam_s`` (n,) are the stable eigenvalues of M, ``lam_u_inv`` (n,) the
    inverses of the unstable ones; ``vs1_t`` = V_s1^T, ``a1_t`` = (V_s2 + C
    V_s1)^T and the constant parts ``vu1_t`` = (V_u1 T)^T, ``a2_t`` = ((V_u2 + C
    V_u1) T)^T (n x n; complex where M has complex eigenvalues), so that P(j|j) = Zr^-1 Xr with
    Zr = (T^T E^T) a1_t + a2_t and Xr = (T^T E^T) vs1_t + vu1_t.

    T combines the columns of each conjugate pair of unstable eigenvectors
    (x_p, x_q = conj x_p) into (x_p + x_q, i (x_p - x_q)): the columns of X and Z
    come in the same conjugate pairs, so X T and Z T are real and the n x n
    inverses are real ones (``pairs`` lists (p, q)).
    """

    lam_s: InexactArray
    lam_u_inv: InexactArray
    G: InexactArray
    vs1_t: InexactArray
    vu1_t: InexactArray
    a1_t: InexactArray
    a2_t: InexactArray
    pairs: tuple[tuple[int, int], ...]
    gain_of_cov: FloatArray  # H^T R^-1 (n x 2): K = P(j|j) H^T R^-1
    P_inf: FloatArray  # steady P(j|j)
    K_inf: FloatArray

    @staticmethod
    def solve(
        phi: FloatArray, q: FloatArray, H: FloatArray, r: FloatArray, P_pred0: FloatArray
    ) -> AxisRiccati | None:
        """The closed form from the run's first predicted covariance, or None where it fails."""
        n = phi.shape[0]
        gain_of_cov = H.T / r
        C = gain_of_cov @ H
        phi_inv_t = np.linalg.inv(phi).T
        M = np.block([[phi + q @ phi_inv_t @ C, q @ phi_inv_t], [phi_inv_t @ C, phi_inv_t]])
        lam_any, V_any = np.linalg.eig(M)  # real arrays when every eigenvalue is real
        order = np.argsort(np.abs(lam_any))
        lam, V = lam_any[order], V_any[:, order]  # kept real when they are: 2-4x cheaper
        if not (abs(lam[n - 1]) < 1.0 - 1e-9 and abs(lam[n]) > 1.0 + 1e-9):
            return None  # a pole on the unit circle: no steady state to decay to
        if np.linalg.cond(V) > _MAX_CONDITION:
            return None
        c = np.linalg.solve(V, np.vstack([P_pred0, np.eye(n)]))
        try:
            G = np.linalg.solve(c[n:].T, c[:n].T).T  # c_s c_u^-1
        except np.linalg.LinAlgError:
            return None
        pairs = _conjugate_pairs(lam[n:])
        if pairs is None:
            return None
        vs1, vu1 = V[:n, :n], V[:n, n:]
        a1 = V[n:, :n] + C @ vs1
        a2 = V[n:, n:] + C @ vu1
        P_inf = np.linalg.solve(a2.T, vu1.T).real  # E = 0
        P_inf = 0.5 * (P_inf + P_inf.T)
        return AxisRiccati(
            lam[:n], 1.0 / lam[n:], G, vs1.T, _pair_rows(vu1.T, pairs, 0), a1.T,
            _pair_rows(a2.T, pairs, 0), pairs, gain_of_cov, P_inf, P_inf @ gain_of_cov,
        )  # fmt: skip

    def filtered(self, j: IntArray) -> FloatArray:
        """P(j|j) (len(j), n, n) for run indices ``j``."""
        n = self.lam_s.shape[0]
        if np.iscomplexobj(self.lam_s):
            jc = j[:, None].astype(np.complex128)
            right, down = np.exp(jc * np.log(self.lam_s)), np.exp(jc * np.log(self.lam_u_inv))
        else:
            right, down = np.power(self.lam_s, j[:, None]), np.power(self.lam_u_inv, j[:, None])
        left = _pair_rows(down[:, :, None] * self.G.T, self.pairs, 1)  # T^T, rows by pairs
        e_t = (left * right[:, None, :]).reshape(-1, n)  # T^T E(j)^T, (len * n, n)
        x_t = np.ascontiguousarray(((e_t @ self.vs1_t).reshape(-1, n, n) + self.vu1_t).real)
        z_t = ((e_t @ self.a1_t).reshape(-1, n, n) + self.a2_t).real
        P: FloatArray = stacked_inverse(z_t) @ x_t  # P^T = P
        return P

    def settle_index(self, length: int, rtol: float) -> int:
        """The first run index from which P(j|j) stays within ``rtol`` of the steady P (sampled).

        Within means in the metric of the steady sigmas: |P - P_inf|[a, b] <= rtol s_a s_b,
        s = sqrt(diag(P_inf)), so every variance is within ``rtol`` relative and the gain
        K = P H^T R^-1 with it.
        """
        sigma = np.sqrt(np.diag(self.P_inf))
        scale = rtol * np.outer(sigma, sigma)

        def settled(j: IntArray) -> NDArray[np.bool_]:
            return np.asarray((np.abs(self.filtered(j) - self.P_inf) <= scale).all(axis=(1, 2)))

        coarse = np.arange(0, length, _SETTLE_STRIDE)
        ok = settled(coarse)
        if not ok[-1]:
            return length
        first = int(np.flatnonzero(~ok)[-1]) + 1 if not ok.all() else 0  # settled from here on
        lo = int(coarse[first - 1]) + 1 if first > 0 else 0
        fine = np.arange(lo, int(coarse[first]) + 1)
        unsettled = np.flatnonzero(~settled(fine))
        return int(fine[unsettled[-1]]) + 1 if unsettled.size else lo

    def matches_exact_steps(
        self, phi: FloatArray, q: FloatArray, H: FloatArray, r: FloatArray, P_pred0: FloatArray,
        length: int,
    ) -> bool:  # fmt: skip
        """Check the closed form against exact steps at the start and at a few later epochs."""
        probes = [j for j in (0, 15, 255, length - 2) if 0 <= j < length - 1]
        P = self.filtered(np.array(sorted({j for p in probes for j in (p, p + 1)})))
        by_j = dict(zip(sorted({j for p in probes for j in (p, p + 1)}), P, strict=True))
        _, _, first = covariance_step(np.eye(len(phi)), np.zeros_like(q), P_pred0, H, r)
        checks = [(first, by_j[0])]
        for j in probes:
            _, _, nxt = covariance_step(phi, q, by_j[j], H, r)
            checks.append((nxt, by_j[j + 1]))
        return all(
            np.abs(want - got).max() <= _CHECK_RTOL * np.abs(want).max() for want, got in checks
        )


def _conjugate_pairs(lam: InexactArray) -> tuple[tuple[int, int], ...] | None:
    """Index pairs (p, q) of complex-conjugate eigenvalues (None if one lacks its partner)."""
    pairs: list[tuple[int, int]] = []
    taken: set[int] = set()
    for p, value in enumerate(lam):
        if p in taken or abs(value.imag) <= 1e-12 * abs(value):
            continue
        partners = [
            q for q in range(p + 1, lam.size)
            if q not in taken and abs(lam[q] - value.conjugate()) <= 1e-9 * abs(value)
        ]  # fmt: skip
        if not partners:
            return None
        pairs.append((p, partners[0]))
        taken.update(pairs[-1])
    return tuple(pairs)


def _pair_rows(a: InexactArray, pairs: tuple[tuple[int, int], ...], axis: int) -> InexactArray:
    """T^T a along ``axis``: rows p, q of each pair become (a_p + a_q, i (a_p - a_q))."""
    if not pairs:
        return a
    out = np.array(a, dtype=np.complex128)
    for p, q in pairs:
        ap = np.take(a, p, axis=axis)
        aq = np.take(a, q, axis=axis)
        index: list[slice | int] = [slice(None)] * a.ndim
        index[axis] = p
        out[tuple(index)] = ap + aq
        index[axis] = q
        out[tuple(index)] = 1j * (ap - aq)
    return out


def stacked_inverse(m: FloatArray) -> FloatArray:
    """Inverses of a stack (L, n, n), by cofactors for n = 2 and 4 (one array operation per
    term for the whole stack, where LAPACK costs a call per matrix), else LAPACK."""
    n = m.shape[-1]
    if n not in (2, 4):
        return np.asarray(np.linalg.inv(m), dtype=np.float64)
    a = np.ascontiguousarray(np.moveaxis(m, (1, 2), (0, 1)))  # (n, n, L): a[i, j] is a row
    b = np.empty_like(a)
    if n == 2:
        det = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
        b[0, 0], b[0, 1], b[1, 0], b[1, 1] = a[1, 1], -a[0, 1], -a[1, 0], a[0, 0]
    else:  # Laplace expansion on the 2x2 minors of rows 0-1 (s) and rows 2-3 (c)
        s0 = a[0, 0] * a[1, 1] - a[1, 0] * a[0, 1]
        s1 = a[0, 0] * a[1, 2] - a[1, 0] * a[0, 2]
        s2 = a[0, 0] * a[1, 3] - a[1, 0] * a[0, 3]
        s3 = a[0, 1] * a[1, 2] - a[1, 1] * a[0, 2]
        s4 = a[0, 1] * a[1, 3] - a[1, 1] * a[0, 3]
        s5 = a[0, 2] * a[1, 3] - a[1, 2] * a[0, 3]
        c5 = a[2, 2] * a[3, 3] - a[3, 2] * a[2, 3]
        c4 = a[2, 1] * a[3, 3] - a[3, 1] * a[2, 3]
        c3 = a[2, 1] * a[3, 2] - a[3, 1] * a[2, 2]
        c2 = a[2, 0] * a[3, 3] - a[3, 0] * a[2, 3]
        c1 = a[2, 0] * a[3, 2] - a[3, 0] * a[2, 2]
        c0 = a[2, 0] * a[3, 1] - a[3, 0] * a[2, 1]
        det = s0 * c5 - s1 * c4 + s2 * c3 + s3 * c2 - s4 * c1 + s5 * c0
        b[0, 0] = a[1, 1] * c5 - a[1, 2] * c4 + a[1, 3] * c3
        b[0, 1] = -a[0, 1] * c5 + a[0, 2] * c4 - a[0, 3] * c3
        b[0, 2] = a[3, 1] * s5 - a[3, 2] * s4 + a[3, 3] * s3
        b[0, 3] = -a[2, 1] * s5 + a[2, 2] * s4 - a[2, 3] * s3
        b[1, 0] = -a[1, 0] * c5 + a[1, 2] * c2 - a[1, 3] * c1
        b[1, 1] = a[0, 0] * c5 - a[0, 2] * c2 + a[0, 3] * c1
        b[1, 2] = -a[3, 0] * s5 + a[3, 2] * s2 - a[3, 3] * s1
        b[1, 3] = a[2, 0] * s5 - a[2, 2] * s2 + a[2, 3] * s1
        b[2, 0] = a[1, 0] * c4 - a[1, 1] * c2 + a[1, 3] * c0
        b[2, 1] = -a[0, 0] * c4 + a[0, 1] * c2 - a[0, 3] * c0
        b[2, 2] = a[3, 0] * s4 - a[3, 1] * s2 + a[3, 3] * s0
        b[2, 3] = -a[2, 0] * s4 + a[2, 1] * s2 - a[2, 3] * s0
        b[3, 0] = -a[1, 0] * c3 + a[1, 1] * c1 - a[1, 2] * c0
        b[3, 1] = a[0, 0] * c3 - a[0, 1] * c1 + a[0, 2] * c0
        b[3, 2] = -a[3, 0] * s3 + a[3, 1] * s1 - a[3, 2] * s0
        b[3, 3] = a[2, 0] * s3 - a[2, 1] * s1 + a[2, 2] * s0
    b /= det
    return np.ascontiguousarray(np.moveaxis(b, (0, 1), (1, 2)))


def run_ends(dt_s: FloatArray, r: FloatArray, full: NDArray[np.bool_]) -> IntArray:
    """Per epoch k, where the run of identical epochs that k belongs to ends (exclusive).

    Identical: the same dt (to 1 us), the same row variances ``r`` (T, m), all rows
    measured (``full`` (T,)). Epoch 0 has no prediction, so it is a run of its own.
    """
    T = dt_s.shape[0]
    dt_keys = np.round(np.asarray(dt_s, dtype=np.float64), 6)
    same = np.zeros(T, dtype=bool)  # epoch k continues epoch k-1's run
    same[1:] = (dt_keys[1:] == dt_keys[:-1]) & full[1:] & full[:-1]
    same[1:] &= (r[1:] == r[:-1]).all(axis=1)
    same[1:2] = False
    starts = np.flatnonzero(~same)
    return np.asarray(np.append(starts[1:], T)[np.cumsum(~same) - 1], dtype=np.intp)


#: A run shorter than this is stepped: the closed form's set-up costs more than the steps.
MIN_CLOSED_RUN = 64
#: The variance given to an absent row (its H row is zeroed, so the value does not matter).
ABSENT_VAR = 1.0


@dataclass(frozen=True, slots=True, eq=False)
class EpochSpan:
    """Epochs ``start .. end - 1`` of a session that share one step: the transition ``phi``,
    ``q`` (identity and zero for epoch 0, which has no prediction), ``H`` with the absent
    rows zeroed, the row variances ``r`` (absent rows at :data:`ABSENT_VAR`) and ``active``
    (m,), the measured rows. ``run`` is True for a run of at least :data:`MIN_CLOSED_RUN`
    identical, fully measured epochs (the closed form may take it); otherwise the span is
    one epoch."""

    start: int
    end: int
    phi: FloatArray
    q: FloatArray
    H: FloatArray
    r: FloatArray
    active: NDArray[np.bool_]
    run: bool


def epoch_spans(
    design: BankDesign, dt_s: FloatArray, r: FloatArray, active: NDArray[np.bool_]
) -> Iterator[EpochSpan]:
    """The one walk over a session's epochs for the covariance recursion (the gain schedule
    and the batch filter): ``dt_s`` (T,), ``r`` (T, m), ``active`` (T, m). Transitions are
    computed once per distinct dt (to 1 us); H and R once per pattern of absent rows."""
    T, N = int(dt_s.shape[0]), design.n_states
    full: NDArray[np.bool_] = np.asarray(active.all(axis=1))
    run_end = run_ends(np.asarray(dt_s, dtype=np.float64), r, full)
    H_full = np.asfortranarray(design.H)
    transitions: dict[float, tuple[FloatArray, FloatArray]] = {}
    masked: dict[bytes, FloatArray] = {}
    eye, zero = np.eye(N, order="F"), np.zeros((N, N), order="F")
    k = 0
    while k < T:
        if k == 0:
            phi, q = eye, zero
        else:
            key = round(float(dt_s[k]), 6)
            if key not in transitions:
                phi_c, q_c = design.transition(key)  # Fortran order for the BLAS calls
                transitions[key] = (np.asfortranarray(phi_c), np.asfortranarray(q_c))
            phi, q = transitions[key]
            end = int(run_end[k])
            if key > 0.0 and full[k] and end - k >= MIN_CLOSED_RUN:
                yield EpochSpan(k, end, phi, q, H_full, r[k], active[k], True)
                k = end
                continue
        rows = active[k]
        if full[k]:
            Hk, rk = H_full, r[k]
        else:
            mask = rows.tobytes()
            cached = masked.get(mask)
            if cached is None:
                cached = masked[mask] = np.asfortranarray(H_full * rows[:, None])
            Hk, rk = cached, np.where(rows, r[k], ABSENT_VAR)
        yield EpochSpan(k, k + 1, phi, q, Hk, rk, rows, False)
        k += 1


def bank_run_covariances(
    design: BankDesign, phi: FloatArray, q: FloatArray, r: FloatArray, P_prev: FloatArray,
    length: int,
) -> tuple[FloatArray, FloatArray, FloatArray] | None:  # fmt: skip
    """(K (L, N, m), P_pred, P_filt (L, N, N)) of a run of ``length`` identical epochs.

    The bank's axes each by :class:`AxisRiccati`, from ``P_prev`` (the filtered P
    before the run); None when the axes are coupled or an axis has no closed form.
    """
    N, m, n = design.n_states, design.n_meas, design.n_per_axis
    P_pred0 = phi @ P_prev @ phi.T + q
    blocks = np.zeros((N, N), dtype=bool)
    for a in range(design.n_axes):
        blocks[design.axis_slice(a), design.axis_slice(a)] = True
    if np.any(P_pred0[~blocks]):
        return None
    K = np.zeros((length, N, m))
    P_pred = np.zeros((length, N, N))
    P_filt = np.zeros((length, N, N))
    j = np.arange(length)
    for a in range(design.n_axes):
        s, rows = design.axis_slice(a), slice(2 * a, 2 * a + 2)
        phi_a, q_a, H_a, r_a = phi[s, s], q[s, s], design.H[rows, s], r[rows]
        ric = AxisRiccati.solve(phi_a, q_a, H_a, r_a, P_pred0[s, s])
        if ric is None or not ric.matches_exact_steps(phi_a, q_a, H_a, r_a, P_pred0[s, s], length):
            return None
        Pf = ric.filtered(j)
        Pp = np.empty_like(Pf)
        Pp[0] = P_pred0[s, s]
        # phi P phi^T + q for every epoch at once: two products on the stacked rows
        left = (Pf[:-1].reshape(-1, n) @ phi_a.T).reshape(-1, n, n)  # P phi^T
        Pp[1:] = (left.transpose(0, 2, 1).reshape(-1, n) @ phi_a.T).reshape(-1, n, n) + q_a
        P_filt[:, s, s] = Pf
        P_pred[:, s, s] = Pp
        K[:, s, rows] = (Pf.reshape(-1, n) @ ric.gain_of_cov).reshape(length, n, 2)
    return K, P_pred, P_filt


# --------------------------------------------------------------------------
# The Riccati recursion at one epoch count, for any model (doubling)
# --------------------------------------------------------------------------

_Lft = tuple[FloatArray, FloatArray, FloatArray]


def _compose(second: _Lft, first: _Lft) -> _Lft:
    """(A, G, H) of second o first, each map P -> H + A P (I + G P)^-1 A^T."""
    a2, g2, h2 = second
    a1, g1, h1 = first
    m = np.linalg.inv(np.eye(a1.shape[0]) + h1 @ g2)
    return a2 @ m @ a1, g1 + a1.T @ g2 @ m @ a1, h2 + a2 @ m @ h1 @ a2.T


def riccati_position_var(
    axis: AxisDesign, velocity: VelocityModel, dt_s: float, r: FloatArray, epochs: int
) -> float:
    """The filter's position variance (m^2) after ``epochs`` updates of a regular run.

    One axis, fixed ``dt_s`` and row variances ``r`` (2,), all rows measured, from the
    axis's prior (no prediction before the first update). The Riccati map
    P -> Q + Phi P (I + G P)^-1 Phi^T, G = H^T R^-1 H, is a linear-fractional map whose
    powers compose in closed form, so epoch n costs O(log n) small products.
    """
    if epochs < 1:
        raise ModelError(f"epochs must be >= 1, got {epochs}")
    phi, q = axis.transition(dt_s)
    H = axis.measurement_matrix(velocity)
    g = H.T @ (H / np.asarray(r, dtype=np.float64)[:, None])
    n = phi.shape[0]
    power: _Lft = (phi, g, q)
    acc: _Lft = (np.eye(n), np.zeros((n, n)), np.zeros((n, n)))
    k = epochs - 1
    while k:
        if k & 1:
            acc = _compose(power, acc)
        k >>= 1
        if k:
            power = _compose(power, power)
    _, p0 = axis.prior()
    a, gg, h = acc
    p_pred = h + a @ p0 @ np.linalg.solve(np.eye(n) + gg @ p0, a.T)
    p_filt = np.linalg.solve(np.eye(n) + p_pred @ g, p_pred)
    return float(p_filt[0, 0])
