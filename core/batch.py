"""Filtering a whole recorded session in one call (the batch path).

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

The state recursion x(j) = A(j) x(j-1) + K(j) z(j), A(j) = (I - K(j) H) Phi,
is then run

* while the gain has not settled: as a two-level scan (chunks of about
  sqrt(L) epochs run side by side, each from zero and with its propagator,
  then chained), exact;
* once it has (P(j|j) within ``settle_rtol`` of the steady P, relative to
  the steady sigmas: :meth:`_AxisRiccati.settle_index`): with
  :func:`scipy.signal.lfilter` on the modes of the constant A.
  The estimates then differ from the exact time-varying filter's by far less
  than their sigma (a test measures it).

Epochs outside such runs (the first, a change of dt or R, absent rows) take
the exact step of :func:`~markovgps.core.kalman.covariance_step`. So does a
run whose closed form does not apply (a model with a pole on the unit circle,
say a constant position with no process noise) or fails its own check
against exact steps. There is no innovation gate here: with a gate the gains
would depend on the data; the daemon's online filter gates.

scipy.signal costs about 45 MB of resident memory; only the batch path
(``markovgps replay``, ``calibrate``, benchmarks) imports this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.signal import lfilter

from .design import BankDesign
from .kalman import _fortran_transition, covariance_step

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]
InexactArray = NDArray[Any]  # float64 where every eigenvalue of M is real, else complex128
IntArray = NDArray[np.intp]

#: Shorter runs of identical epochs are stepped: the closed form's set-up costs about 40 steps.
_MIN_RUN = 64
#: Sampling interval of the search for the epoch at which the gain has settled.
_SETTLE_STRIDE = 256
#: Above this condition number an eigenvector basis is not trusted.
_MAX_CONDITION = 1e8
#: The closed form must agree with exact steps to this relative tolerance.
_CHECK_RTOL = 1e-8


@dataclass(frozen=True)
class SessionEstimate:
    """Filtered states (T, N) and the filter's own position variances (T, axes)."""

    x: FloatArray
    position_var_m2: FloatArray
    steady_epochs: int  # epochs that ran on the steady-state recursion on every axis


@dataclass(frozen=True)
class _AxisRiccati:
    """The closed-form covariance of one axis over a run (module docstring).

    ``lam_s`` (n,) are the stable eigenvalues of M, ``lam_u_inv`` (n,) the
    inverses of the unstable ones; ``vs1_t`` = V_s1^T, ``a1_t`` = (V_s2 + C
    V_s1)^T and the constant parts ``vu1_t`` = (V_u1 T)^T, ``a2_t`` = ((V_u2 + C
    V_u1) T)^T (n x n, complex), so that P(j|j) = Zr^-1 Xr with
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
    ) -> _AxisRiccati | None:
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
        return _AxisRiccati(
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
        P: FloatArray = _inverse(z_t) @ x_t  # P^T = P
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


def _inverse(m: FloatArray) -> FloatArray:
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


def _affine_scan(A: FloatArray, b: FloatArray, x0: FloatArray) -> FloatArray:
    """States (L, n) of x(j) = A(j) x(j-1) + b(j) from x(-1) = ``x0``; A (L, n, n), b (L, n).

    Two levels: the L epochs are cut into C chunks of B ~ sqrt(L), run side by side (each from
    zero, together with its propagator A(j)...A(first)), then chained chunk by chunk. About
    2 sqrt(L) array operations instead of L steps; exact up to rounding.
    """
    L, n = b.shape
    B = max(1, math.isqrt(L - 1) + 1)
    C = -(-L // B)
    pad = C * B - L
    if pad:
        A = np.concatenate([A, np.broadcast_to(np.eye(n), (pad, n, n))])
        b = np.concatenate([b, np.zeros((pad, n))])
    A_t = A.reshape(C, B, n, n).transpose(1, 0, 2, 3)  # (B, C, n, n)
    b_t = b.reshape(C, B, n).transpose(1, 0, 2)
    S = np.empty((B, C, n, n + 1))  # per chunk: [propagator | response from zero]
    S[0, :, :, :n] = A_t[0]
    S[0, :, :, n] = b_t[0]
    for i in range(1, B):
        np.matmul(A_t[i], S[i - 1], out=S[i])
        S[i, :, :, n] += b_t[i]
    starts = np.empty((C, n))
    x = x0
    for c in range(C):
        starts[c] = x
        x = S[B - 1, c, :, :n] @ x + S[B - 1, c, :, n]
    out: FloatArray = np.einsum("bcij,cj->cbi", S[..., :n], starts)
    out += S[..., n].transpose(1, 0, 2)
    return out.reshape(C * B, n)[:L]


def _run_modes(A: FloatArray, K: FloatArray, x_prev: FloatArray, z: FloatArray) -> FloatArray:
    """States (L, n) of x(j) = A x(j-1) + K z(j) (constant A, K) on A's modes."""
    inputs = z @ K.T
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) > _MAX_CONDITION:  # (nearly) defective: scan it, still exact
        return _affine_scan(np.broadcast_to(A, (z.shape[0], *A.shape)), inputs, x_prev)
    V_inv = np.linalg.inv(V)
    modes_in = inputs @ V_inv.T  # (L, n) complex
    y0 = V_inv @ x_prev
    modes = np.empty_like(modes_in)
    for i, li in enumerate(lam):
        modes[:, i], _ = lfilter([1.0], [1.0, -li], modes_in[:, i], zi=[li * y0[i]])
    return np.asarray((modes @ V.T).real)


def _closed_form_run(
    design: BankDesign,
    phi: FloatArray,
    q: FloatArray,
    r: FloatArray,
    x_prev: FloatArray,
    P_prev: FloatArray,
    z: FloatArray,
    settle_rtol: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, int] | None:
    """(x (L, N), position variances (L, axes), x_end, P_end, steady epochs) of one run.

    None when the closed form does not apply to some axis (the caller steps instead).
    """
    L, N = z.shape[0], design.n_states
    P_pred0 = phi @ P_prev @ phi.T + q
    blocks = np.zeros((N, N), dtype=bool)
    for a in range(design.n_axes):
        blocks[design.axis_slice(a), design.axis_slice(a)] = True
    if np.any(P_pred0[~blocks]):
        return None  # the axes are coupled: the per-axis closed form does not apply
    x_out = np.empty((L, N))
    pvar = np.empty((L, design.n_axes))
    x_end = np.empty(N)
    P_end = np.zeros((N, N))
    steady_from = 0
    for a in range(design.n_axes):
        s, rows = design.axis_slice(a), slice(2 * a, 2 * a + 2)
        phi_a, q_a, H_a, r_a = phi[s, s], q[s, s], design.H[rows, s], r[rows]
        ric = _AxisRiccati.solve(phi_a, q_a, H_a, r_a, P_pred0[s, s])
        if ric is None or not ric.matches_exact_steps(phi_a, q_a, H_a, r_a, P_pred0[s, s], L):
            return None
        settle = ric.settle_index(L, settle_rtol)
        steady_from = max(steady_from, settle)
        x_a, z_a = x_prev[s], z[:, rows]
        if settle:
            P = ric.filtered(np.arange(settle))
            n = phi_a.shape[0]
            K = (P.reshape(-1, n) @ ric.gain_of_cov).reshape(settle, n, -1)
            A = phi_a - (K.reshape(-1, K.shape[2]) @ (H_a @ phi_a)).reshape(settle, n, n)
            x_out[:settle, s] = _affine_scan(A, np.einsum("jnm,jm->jn", K, z_a[:settle]), x_a)
            pvar[:settle, a] = P[:, 0, 0]
            x_a, P_end[s, s] = x_out[settle - 1, s], P[-1]
        if settle < L:
            A_inf = phi_a - ric.K_inf @ (H_a @ phi_a)
            x_out[settle:, s] = _run_modes(A_inf, ric.K_inf, x_a, z_a[settle:])
            pvar[settle:, a] = ric.P_inf[0, 0]
            P_end[s, s] = ric.P_inf
        x_end[s] = x_out[-1, s]
    return x_out, pvar, x_end, P_end, L - steady_from


def filter_session(
    design: BankDesign,
    dt_s: FloatArray,
    z: FloatArray,
    r: FloatArray,
    *,
    settle_rtol: float = 1e-3,
) -> SessionEstimate:
    """Filter a session: ``dt_s`` (T,) intervals (dt_s[0] ignored), ``z`` (T, m), NaN = absent.

    ``r`` is (m,) or (T, m). Runs of epochs with identical (dt, R, all rows)
    take the closed form (exact time-varying gains, then the steady-state
    recursion once the gain has settled); every other epoch an exact step.
    """
    T, m, N = z.shape[0], design.n_meas, design.n_states
    r_t = np.broadcast_to(np.asarray(r, dtype=np.float64), (T, m))
    active = ~np.isnan(z)
    full: NDArray[np.bool_] = np.asarray(active.all(axis=1))
    dt_keys = np.round(np.asarray(dt_s, dtype=np.float64), 6)
    # epochs whose (dt, R, rows) equal the previous epoch's continue its run
    same: NDArray[np.bool_] = np.zeros(T, dtype=bool)
    same[1:] = (dt_keys[1:] == dt_keys[:-1]) & full[1:] & full[:-1]
    same[1:] &= (r_t[1:] == r_t[:-1]).all(axis=1)
    same[1] = False  # epoch 0 has no prediction: it starts no run
    starts = np.flatnonzero(~same)
    run_end = np.append(starts[1:], T)[np.cumsum(~same) - 1]  # per epoch: where its run ends
    x_out = np.empty((T, N))
    pvar = np.empty((T, design.n_axes))
    pos = design.position_index
    H = np.asfortranarray(design.H)
    dot = np.dot
    x, P = design.prior()
    transitions: dict[float, tuple[FloatArray, FloatArray]] = {}
    steady_epochs = 0
    k = 0
    while k < T:
        if k == 0:
            phi, q = np.eye(N), np.zeros((N, N))
        else:
            dk = float(dt_keys[k])
            if dk not in transitions:
                transitions[dk] = _fortran_transition(design, dk)
            phi, q = transitions[dk]
            end = int(run_end[k])
            if dk > 0.0 and full[k] and end - k >= _MIN_RUN:
                run = _closed_form_run(design, phi, q, r_t[k], x, P, z[k:end], settle_rtol)
                if run is not None:
                    x_out[k:end], pvar[k:end], x, P, steady = run
                    steady_epochs += steady
                    k = end
                    continue
        if full[k]:
            Hk, rk, zk = H, r_t[k], z[k]
        else:  # absent rows: zero rows of H, zero gain (exact)
            Hk = np.asfortranarray(H * active[k][:, None])
            rk = np.where(active[k], r_t[k], 1.0)
            zk = np.where(active[k], z[k], 0.0)
        K, _, P = covariance_step(phi, q, P, Hk, rk)
        xp = dot(phi, x)
        x = xp + dot(K, zk - dot(Hk, xp))
        x_out[k] = x
        pvar[k] = P.diagonal()[pos]
        k += 1
    return SessionEstimate(x_out, pvar, steady_epochs)
