"""Filtering a whole recorded session in one call (the batch path).

The gains of a Kalman filter depend only on dt, R and which rows are
measured, not on the data. Over a run of epochs with the same (dt, R, all
rows measured) the covariance has a closed form
(:class:`~markovgps.core.riccati.AxisRiccati`), so the exact time-varying
gains of a whole run are a handful of vectorised array operations instead of
a step per epoch.

The state recursion x(j) = A(j) x(j-1) + K(j) z(j), A(j) = (I - K(j) H) Phi,
is then run

* while the gain has not settled: as a two-level scan (chunks of about
  sqrt(L) epochs run side by side, each from zero and with its propagator,
  then chained), exact;
* once it has (P(j|j) within ``settle_rtol`` of the steady P, relative to
  the steady sigmas: :meth:`AxisRiccati.settle_index`): with
  :func:`scipy.signal.lfilter` on the modes of the constant A.
  The estimates then differ from the exact time-varying filter's by far less
  than their sigma (a test measures it).

Epochs outside such runs (the first, a change of dt or R, absent rows) take
the exact step of :func:`~markovgps.core.riccati.covariance_step`. So does a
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
from .riccati import AxisRiccati, covariance_step, epoch_spans

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]
InexactArray = NDArray[Any]  # float64 where every eigenvalue of M is real, else complex128
IntArray = NDArray[np.intp]

#: Above this condition number an eigenvector basis is not trusted.
_MAX_CONDITION = 1e8


@dataclass(frozen=True)
class SessionEstimate:
    """Filtered states (T, N) and the filter's own position variances (T, axes)."""

    x: FloatArray
    position_var_m2: FloatArray
    steady_epochs: int  # epochs that ran on the steady-state recursion on every axis


def affine_scan(A: FloatArray, b: FloatArray, x0: FloatArray) -> FloatArray:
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
        return affine_scan(np.broadcast_to(A, (z.shape[0], *A.shape)), inputs, x_prev)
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
        ric = AxisRiccati.solve(phi_a, q_a, H_a, r_a, P_pred0[s, s])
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
            x_out[:settle, s] = affine_scan(A, np.einsum("jnm,jm->jn", K, z_a[:settle]), x_a)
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
    x_out = np.empty((T, N))
    pvar = np.empty((T, design.n_axes))
    pos = design.position_index
    dot = np.dot
    x, P = design.prior()
    steady_epochs = 0
    for span in epoch_spans(design, np.asarray(dt_s, dtype=np.float64), r_t, active):
        k, end = span.start, span.end
        if span.run:
            run = _closed_form_run(design, span.phi, span.q, span.r, x, P, z[k:end], settle_rtol)
            if run is not None:
                x_out[k:end], pvar[k:end], x, P, steady = run
                steady_epochs += steady
                continue
        for j in range(k, end):  # exact steps; absent rows: zero rows of H, zero gain
            K, _, P = covariance_step(span.phi, span.q, P, span.H, span.r)
            xp = dot(span.phi, x)
            x = xp + dot(K, np.where(span.active, z[j], 0.0) - dot(span.H, xp))
            x_out[j] = x
            pvar[j] = P.diagonal()[pos]
    return SessionEstimate(x_out, pvar, steady_epochs)
