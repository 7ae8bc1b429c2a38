"""Seeded simulation of truth + correlated error + white noise (MODEL.md sections 2, 3, 5).

The true system is an augmented :class:`~markovgps.core.design.BankDesign`
(its vehicle and error models are the truth). Each seed has its own
``numpy.random.Generator``, so a seed's session does not depend on how many
other seeds are simulated with it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .design import BankDesign
from .errors import ModelError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SimulatedSessions:
    """Simulated sessions, one per seed.

    ``t_s`` (T,) epoch times; ``states`` (S, T, N) true augmented states
    [x, x', u, u'] per axis; ``z`` (S, T, m) measurements [position, velocity]
    per axis; ``seeds`` (S,).
    """

    t_s: FloatArray
    states: FloatArray
    z: FloatArray
    seeds: tuple[int, ...]

    def true_position_m(self, truth: BankDesign) -> FloatArray:
        """True antenna position per axis (S, T, axes)."""
        return self.states[..., truth.position_index]


def psd_sqrt(a: FloatArray) -> FloatArray:
    """A square root L (L L^T = a) of a symmetric positive semi-definite matrix."""
    w, v = np.linalg.eigh(0.5 * (a + a.T))
    return np.asarray(v * np.sqrt(np.clip(w, 0.0, None)), dtype=np.float64)


def truth_prior_covariance(truth: BankDesign, position_sigma_m: float) -> FloatArray:
    """Covariance of the true initial state: x ~ N(0, sigma^2), x' ~ N(0, sigma_x^2),
    [u, u'] stationary."""
    _, p0 = truth.prior()
    p0[truth.position_index, truth.position_index] = position_sigma_m**2
    return p0


def simulate(
    truth: BankDesign,
    *,
    initial_covariance: FloatArray,
    white_var: FloatArray,
    dt_s: float,
    epochs: int,
    seeds: Sequence[int],
) -> SimulatedSessions:
    """Simulate ``len(seeds)`` sessions of ``epochs`` epochs at a fixed ``dt_s``.

    ``white_var`` (m,) is the variance of the white measurement noise V per
    row; the measurement is z = H s + V with the truth's H.
    """
    if not truth.augmented:
        raise ModelError("the true system must carry the error state (an augmented design)")
    if epochs < 1:
        raise ModelError(f"epochs must be >= 1, got {epochs}")
    N, m = truth.n_states, truth.n_meas
    phi, q = truth.transition(dt_s)
    q_sqrt = psd_sqrt(q)
    p0_sqrt = psd_sqrt(initial_covariance)
    v_sigma = np.sqrt(np.asarray(white_var, dtype=np.float64))
    S = len(seeds)
    w = np.empty((S, epochs, N))
    v = np.empty((S, epochs, m))
    s0 = np.empty((S, N))
    for i, seed in enumerate(seeds):
        rng = np.random.default_rng(seed)
        s0[i] = p0_sqrt @ rng.standard_normal(N)
        w[i] = rng.standard_normal((epochs, N)) @ q_sqrt.T
        v[i] = rng.standard_normal((epochs, m)) * v_sigma
    states = np.empty((S, epochs, N))
    s = s0
    states[:, 0] = s
    phi_t = phi.T
    for k in range(1, epochs):
        s = s @ phi_t + w[:, k]
        states[:, k] = s
    z = states @ truth.H.T + v
    t_s = np.arange(epochs, dtype=np.float64) * dt_s
    return SimulatedSessions(t_s, states, z, tuple(int(x) for x in seeds))


class StreamingSimulator:
    """One seeded session, generated block by block without end (for the ``sim:`` receiver).

    The same model as :func:`simulate`; the state carries over from block to
    block, so the session is one continuous realisation. ``next_block(n)``
    returns (states (n, N), z (n, m)).
    """

    def __init__(
        self,
        truth: BankDesign,
        *,
        initial_covariance: FloatArray,
        white_var: FloatArray,
        dt_s: float,
        seed: int,
    ) -> None:
        if not truth.augmented:
            raise ModelError("the true system must carry the error state (an augmented design)")
        self.truth = truth
        self.dt_s = dt_s
        phi, q = truth.transition(dt_s)
        self._phi_t = phi.T
        self._q_sqrt_t = psd_sqrt(q).T
        self._v_sigma = np.sqrt(np.asarray(white_var, dtype=np.float64))
        self._rng = np.random.default_rng(seed)
        self._state = psd_sqrt(initial_covariance) @ self._rng.standard_normal(truth.n_states)
        self._started = False

    def next_block(self, n: int) -> tuple[FloatArray, FloatArray]:
        """The next ``n`` epochs: true states (n, N) and measurements (n, m)."""
        N, m = self.truth.n_states, self.truth.n_meas
        w = self._rng.standard_normal((n, N)) @ self._q_sqrt_t
        v = self._rng.standard_normal((n, m)) * self._v_sigma
        states = np.empty((n, N))
        s = self._state
        for k in range(n):
            if self._started or k > 0:
                s = s @ self._phi_t + w[k]
            states[k] = s
        self._started = True
        self._state = s
        return states, states @ self.truth.H.T + v
