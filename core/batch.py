"""Filtering a whole recorded session in one call (the batch path).

The gains of a Kalman filter depend only on dt, R and which rows are
measured, not on the data. Once they have settled, a run of epochs with the
same (dt, R, rows) is a fixed linear recursion

    x(k) = A x(k-1) + K z(k),   A = (I - K H) Phi,

which this module runs with :func:`scipy.signal.lfilter` on the modes of A
(A = V diag(lambda) V^-1 per axis, each mode a first-order filter), about a
hundred times faster than stepping. Until the gains have settled (about an
hour for the quasi-static model) and around every change of dt, R or rows,
the exact time-varying recursion runs, epoch by epoch.

"Settled" means the gain is within ``settle_rtol`` (relative, max norm) of the
steady-state gain from the discrete algebraic Riccati equation. The estimates
then differ from the exact time-varying filter's by far less than their
sigma (a test measures it). There is no innovation gate here: with a gate the
gains would depend on the data; the daemon's online filter gates.

scipy.signal costs about 45 MB of resident memory; only the batch path
(``markovgps replay``, ``calibrate``, benchmarks) imports this module.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_discrete_are
from scipy.signal import lfilter

from .design import BankDesign
from .kalman import _fortran_transition, covariance_step

FloatArray = NDArray[np.float64]

_MAX_MODE_CONDITION = 1e8


@dataclass(frozen=True)
class SessionEstimate:
    """Filtered states (T, N) and the filter's own position variances (T, axes)."""

    x: FloatArray
    position_var_m2: FloatArray
    steady_epochs: int  # how many epochs ran on the steady-state recursion


def _steady_gain(
    design: BankDesign, phi: FloatArray, q: FloatArray, r: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(K_inf, P_filt_inf) of the time-invariant filter, from the DARE."""
    H = design.H
    R = np.diag(r)
    p_pred = solve_discrete_are(phi.T, H.T, q, R)
    S = H @ p_pred @ H.T + R
    K = np.linalg.solve(S, H @ p_pred).T
    ikh = np.eye(design.n_states) - K @ H
    p_filt = ikh @ p_pred @ ikh.T + K @ R @ K.T
    return K, 0.5 * (p_filt + p_filt.T)


def _run_linear(
    design: BankDesign, A: FloatArray, K: FloatArray, x_prev: FloatArray, z: FloatArray
) -> FloatArray:
    """States (n, N) of x(k) = A x(k-1) + K z(k) from x_prev, axis by axis on A's modes."""
    n_ep = z.shape[0]
    N = design.n_states
    out = np.empty((n_ep, N))
    u_all = z @ K.T  # (n, N): input of each state
    for a in range(design.n_axes):
        s = design.axis_slice(a)
        Aa = A[s, s]
        lam, V = np.linalg.eig(Aa)
        if np.linalg.cond(V) > _MAX_MODE_CONDITION:
            # (nearly) defective: step it, still exact
            xa = x_prev[s].copy()
            for k in range(n_ep):
                xa = Aa @ xa + u_all[k, s]
                out[k, s] = xa
            continue
        V_inv = np.linalg.inv(V)
        modes_in = u_all[:, s] @ V_inv.T  # (n, n_a) complex
        y0 = V_inv @ x_prev[s]
        modes = np.empty_like(modes_in)
        for i, li in enumerate(lam):
            modes[:, i], _ = lfilter([1.0], [1.0, -li], modes_in[:, i], zi=[li * y0[i]])
        out[:, s] = (modes @ V.T).real
    return out


def filter_session(
    design: BankDesign,
    dt_s: FloatArray,
    z: FloatArray,
    r: FloatArray,
    *,
    settle_rtol: float = 1e-3,
) -> SessionEstimate:
    """Filter a session: ``dt_s`` (T,) intervals (dt_s[0] ignored), ``z`` (T, m), NaN = absent.

    ``r`` is (m,) or (T, m). Exact time-varying steps until the gain settles,
    then the steady-state recursion for each run of identical (dt, R, rows).
    """
    T, m, N = z.shape[0], design.n_meas, design.n_states
    r_t = np.broadcast_to(np.asarray(r, dtype=np.float64), (T, m))
    active = ~np.isnan(z)
    full: NDArray[np.bool_] = np.asarray(active.all(axis=1))
    dt_keys = np.round(np.asarray(dt_s, dtype=np.float64), 6)
    # epochs whose (dt, R, rows) equal the previous epoch's: runs of these can go steady
    same: NDArray[np.bool_] = np.zeros(T, dtype=bool)
    same[1:] = (dt_keys[1:] == dt_keys[:-1]) & full[1:] & full[:-1]
    same[1:] &= (r_t[1:] == r_t[:-1]).all(axis=1)
    same[1] = False  # epoch 1 is the first with a prediction; epoch 0 has none
    x_out = np.empty((T, N))
    pvar = np.empty((T, design.n_axes))
    pos = design.position_index
    H = np.asfortranarray(design.H)
    dot = np.dot
    x, P = design.prior()
    transitions: dict[float, tuple[FloatArray, FloatArray]] = {}
    steady: dict[tuple[float, bytes], tuple[FloatArray, FloatArray, FloatArray]] = {}
    steady_epochs = 0
    run_length = 0  # exact steps so far in the current run of identical epochs
    K = np.zeros((N, m))  # the last exact step's gain
    k = 0
    while k < T:
        if k == 0:
            phi, q = np.eye(N), np.zeros((N, N))
        else:
            dk = float(dt_keys[k])
            if dk not in transitions:
                transitions[dk] = _fortran_transition(design, dk)
            phi, q = transitions[dk]
        run_length = run_length + 1 if same[k] else 0
        if run_length >= 2 and run_length % 16 == 0:
            key = (float(dt_keys[k]), r_t[k].tobytes())
            if key not in steady:
                K_inf, P_inf = _steady_gain(design, phi, q, r_t[k])
                steady[key] = (K_inf, P_inf, (np.eye(N) - K_inf @ H) @ phi)
            K_inf, P_inf, A = steady[key]
            if np.abs(K - K_inf).max() <= settle_rtol * np.abs(K_inf).max():
                breaks = np.flatnonzero(~same[k + 1 :])
                end = k + 1 + int(breaks[0]) if breaks.size else T
                x_out[k:end] = _run_linear(design, A, K_inf, x, z[k:end])
                pvar[k:end] = P_inf[pos, pos]
                x, P = x_out[end - 1].copy(), P_inf.copy()
                steady_epochs += end - k
                k = end
                run_length = 0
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
