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
        Ck = np.linalg.solve(Pp, schedule.phi[k + 1] @ Pf).T
        P = Pf + Ck @ (Ps[k + 1] - Pp) @ Ck.T
        C[k] = Ck
        Ps[k] = 0.5 * (P + P.T)
    return SmootherGains(C, Ps)


def smooth(gains: SmootherGains, x_pred: FloatArray, x_filt: FloatArray) -> FloatArray:
    """Smoothed states (..., T, N) of forward passes ``x_pred``, ``x_filt`` (..., T, N)."""
    xs = np.empty_like(x_filt)
    T = x_filt.shape[-2]
    xs[..., T - 1, :] = x_filt[..., T - 1, :]
    for k in range(T - 2, -1, -1):
        d = xs[..., k + 1, :] - x_pred[..., k + 1, :]
        xs[..., k, :] = x_filt[..., k, :] + d @ gains.C[k].T
    return xs
