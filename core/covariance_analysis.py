"""Exact expected error covariance of a filter's gains run on the true system.

A filter whose model is wrong (the paper's standard filter, which calls the
correlated error white) reports a P that has nothing to do with its real error.
Its real error follows from running its gain sequence on the *true* system:
with truth s (augmented model, true parameters) and estimate x_hat,

    s(k)     = Phi_t s(k-1) + w(k)
    z(k)     = H_t s(k) + v(k)
    x_hat(k) = (I - K(k) H_f) Phi_f x_hat(k-1) + K(k) z(k)

so the joint vector [s; x_hat] is linear in the noises and its covariance
propagates exactly:  J(k) = M J(k-1) M^T + N blockdiag(Q_t, R_t) N^T  with
M = [[Phi_t, 0], [K H_t Phi_t, (I - K H_f) Phi_f]], N = [[I, 0], [K H_t, K]].
The position error x - x_hat then has variance d^T J d. For a correctly
specified filter this reproduces the filter's own P (a check in the tests).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .design import BankDesign
from .kalman import GainSchedule

FloatArray = NDArray[np.float64]


def position_error_variance(
    truth: BankDesign,
    truth_P0: FloatArray,
    truth_r: FloatArray,
    dt_s: FloatArray,
    schedule: GainSchedule,
) -> FloatArray:
    """Expected squared position error per epoch and axis (T, axes), m^2.

    ``truth`` is the true system (augmented, true parameters and the true
    velocity model), ``truth_P0`` (Nt, Nt) the covariance of its initial state,
    ``truth_r`` (m,) the true white-noise variances, ``dt_s`` (T,) the epoch
    intervals used by ``schedule`` (the filter's gains; any design).
    The filter's prior mean is taken as the truth's mean (zero).
    """
    T = schedule.epochs
    Nt, Nf, m = truth.n_states, schedule.design.n_states, truth.n_meas
    Ht, Hf = truth.H, schedule.design.H
    rt = np.asarray(truth_r, dtype=np.float64)
    J = np.zeros((Nt + Nf, Nt + Nf))
    J[:Nt, :Nt] = truth_P0
    pos_t = truth.position_index
    pos_f = schedule.design.position_index
    out = np.empty((T, truth.n_axes))
    transitions: dict[float, tuple[FloatArray, FloatArray]] = {}
    M = np.zeros((Nt + Nf, Nt + Nf))
    Nmat = np.zeros((Nt + Nf, Nt + m))
    Nmat[:Nt, :Nt] = np.eye(Nt)
    W = np.zeros((Nt + m, Nt + m))
    W[Nt:, Nt:] = np.diag(rt)
    eye_f = np.eye(Nf)
    last: tuple[float, bytes] | None = None
    Hf_act = Ht_act = Ht_phi = Hf
    for k in range(T):
        act = schedule.active[k]
        key = 0.0 if k == 0 else round(float(dt_s[k]), 6)
        if (key, act.tobytes()) != last:
            if key == 0.0:
                phi_t, q_t = np.eye(Nt), np.zeros((Nt, Nt))
            else:
                if key not in transitions:
                    transitions[key] = truth.transition(key)
                phi_t, q_t = transitions[key]
            Hf_act = Hf * act[:, None]
            Ht_act = Ht * act[:, None]
            Ht_phi = Ht_act @ phi_t
            M[:Nt, :Nt] = phi_t
            W[:Nt, :Nt] = q_t
            last = (key, act.tobytes())
        K = schedule.K[k] * act
        M[Nt:, :Nt] = K @ Ht_phi
        M[Nt:, Nt:] = (eye_f - K @ Hf_act) @ schedule.phi[k]
        Nmat[Nt:, :Nt] = K @ Ht_act
        Nmat[Nt:, Nt:] = K
        J = M @ J @ M.T + Nmat @ W @ Nmat.T
        # error e_a = s[pos_t[a]] - x_hat[pos_f[a]]
        out[k] = J[pos_t, pos_t] + J[Nt + pos_f, Nt + pos_f] - 2.0 * J[pos_t, Nt + pos_f]
    return out
