"""Rauch-Tung-Striebel fixed-interval smoother over a filter's forward pass.

For a recorded session the estimate at epoch k may use the epochs after it:

    C(k)    = P(k) Phi(k+1)^T P(k+1|k)^-1
    Xs(k)   = X(k) + C(k) (Xs(k+1) - X(k+1|k))
    Ps(k)   = P(k) + C(k) (Ps(k+1) - P(k+1|k)) C(k)^T

The gains C depend only on the covariances, so like the filter's gains they are
computed once (:func:`smoother_gains`) and applied to any number of data sets
(:func:`smooth`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .kalman import GainSchedule

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SmootherGains:
    """Backward gains ``C`` (T-1, N, N) and smoothed covariances ``P_smooth`` (T, N, N)."""

    C: FloatArray
    P_smooth: FloatArray


def smoother_gains(schedule: GainSchedule) -> SmootherGains:
    """The RTS gains and smoothed covariances of a forward gain schedule."""
    T, N = schedule.epochs, schedule.design.n_states
    C = np.empty((max(T - 1, 0), N, N))
    Ps = np.empty((T, N, N))
    Ps[-1] = schedule.P_filt[-1]
    for k in range(T - 2, -1, -1):
        Pf = schedule.P_filt[k]
        Pp = schedule.P_pred[k + 1]
        # C = Pf Phi^T Pp^-1  <=>  Pp C^T = Phi Pf  (Pp, Pf symmetric)
        Ck = _gain(Pp, schedule.phi[k + 1] @ Pf)
        P = Pf + Ck @ (Ps[k + 1] - Pp) @ Ck.T
        C[k] = Ck
        Ps[k] = 0.5 * (P + P.T)
    return SmootherGains(C, Ps)


def _gain(Pp: FloatArray, phi_pf: FloatArray) -> FloatArray:
    """C = (Pp^-1 Phi Pf)^T; the pseudo-inverse where Pp is singular (states without
    process noise and without spread, e.g. a static antenna's velocity: their gain is 0)."""
    try:
        return np.asarray(np.linalg.solve(Pp, phi_pf).T, dtype=np.float64)
    except np.linalg.LinAlgError:
        return np.asarray((np.linalg.pinv(Pp, rcond=1e-13, hermitian=True) @ phi_pf).T)


def smooth(gains: SmootherGains, x_pred: FloatArray, x_filt: FloatArray) -> FloatArray:
    """Smoothed states (..., T, N) of forward passes ``x_pred``, ``x_filt`` (..., T, N)."""
    xs = np.empty_like(x_filt)
    T = x_filt.shape[-2]
    xs[..., T - 1, :] = x_filt[..., T - 1, :]
    for k in range(T - 2, -1, -1):
        d = xs[..., k + 1, :] - x_pred[..., k + 1, :]
        xs[..., k, :] = x_filt[..., k, :] + d @ gains.C[k].T
    return xs


def rts(
    phi: FloatArray, x_pred: FloatArray, P_pred: FloatArray, x_filt: FloatArray, P_filt: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """RTS over one recorded forward pass: ``phi`` (T, N, N) the transition into each epoch,
    ``x_pred``/``x_filt`` (T, N), ``P_pred``/``P_filt`` (T, N, N). Returns (xs (T, N),
    Ps (T, N, N)).

    C(k) = P(k) Phi(k+1)^T P(k+1|k)^+ with the pseudo-inverse, so that states without
    process noise and without spread (a static antenna's velocity, an error component of
    zero variance) give a zero gain instead of a singular matrix.
    """
    T = x_filt.shape[0]
    xs, Ps = x_filt.copy(), P_filt.copy()
    for k in range(T - 2, -1, -1):
        Pp = P_pred[k + 1]
        A = phi[k + 1] @ P_filt[k]
        Ck = (np.linalg.pinv(Pp, rcond=1e-13, hermitian=True) @ A).T
        xs[k] = x_filt[k] + Ck @ (xs[k + 1] - x_pred[k + 1])
        P = P_filt[k] + Ck @ (Ps[k + 1] - Pp) @ Ck.T
        Ps[k] = 0.5 * (P + P.T)
    return xs, Ps
