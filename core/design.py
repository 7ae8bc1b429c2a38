"""What a filter believes: per-axis models, the measurement model, and the dense matrices.

A filter bank runs one model per axis (east, north, up, or the paper's x, y,
z). An axis is *augmented* (state [x, x', u, u'], MODEL.md section 5) when it
has an error model, and *standard* (state [x, x'], the paper's baseline) when it
has none. The bank stacks the axes into one dense state: axis ``a`` owns the
states ``a*n .. a*n+n-1`` and the measurement rows ``2a`` (position) and ``2a+1``
(velocity).

Measurement models (chosen by configuration):

* ``paper`` - the receiver's velocity carries the error's rate:
  z = [x + u, x' + u'] + v (MODEL.md section 5). With this H a moving vehicle
  gains nothing: the vehicle's own random walk and the error are told apart
  only by their spectra, which overlap once the antenna moves.
* ``doppler`` - the velocity is a Doppler velocity, whose error is white and
  unrelated to the position error: z = [x + u, x'] + v. The error u then stays
  separable while moving, because the velocity pins x' directly. Receivers
  derive velocity from Doppler, so this is the daemon's default.

For a standard (2-state) axis both give z = [x, x'] + v: its R must then hold
the whole error.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from .errors import ModelError
from .models import ErrorModel, VehicleModel, error_transition, vehicle_transition

FloatArray = NDArray[np.float64]

#: Prior variance of a position nobody knows yet (m^2): "diffuse", 10 km sigma.
DIFFUSE_POSITION_VAR_M2 = 1.0e8


class VelocityModel(enum.StrEnum):
    """How the measured velocity relates to the state (see the module docstring)."""

    PAPER = "paper"
    DOPPLER = "doppler"


@dataclass(frozen=True, slots=True)
class AxisDesign:
    """One axis: the vehicle model and, for the augmented filter, the error model."""

    vehicle: VehicleModel
    error: ErrorModel | None = None

    @property
    def n_states(self) -> int:
        """4 for an augmented axis, 2 for a standard one."""
        return 2 if self.error is None else 4

    def transition(self, dt_s: float) -> tuple[FloatArray, FloatArray]:
        """(Phi, Q) of this axis over ``dt_s`` (n x n each, exact)."""
        phi_v, q_v = vehicle_transition(self.vehicle, dt_s)
        if self.error is None:
            return phi_v, q_v
        phi_e, q_e = error_transition(self.error, dt_s)
        phi = np.zeros((4, 4))
        q = np.zeros((4, 4))
        phi[:2, :2], phi[2:, 2:] = phi_v, phi_e
        q[:2, :2], q[2:, 2:] = q_v, q_e
        return phi, q

    def measurement_matrix(self, velocity: VelocityModel) -> FloatArray:
        """H of this axis (2 x n): rows position, velocity."""
        if self.error is None:
            return np.eye(2)
        if velocity is VelocityModel.PAPER:
            return np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0]])
        return np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0]])

    def prior(self, position_m: float = 0.0) -> tuple[FloatArray, FloatArray]:
        """(x0, P0): diffuse position, velocity N(0, sigma_x^2), error at its stationary law."""
        n = self.n_states
        x0 = np.zeros(n)
        x0[0] = position_m
        p0 = np.zeros((n, n))
        p0[0, 0] = DIFFUSE_POSITION_VAR_M2
        p0[1, 1] = self.vehicle.sigma_x_mps**2
        if self.error is not None:
            p0[2:, 2:] = self.error.stationary_covariance
        return x0, p0


@dataclass(frozen=True)
class BankDesign:
    """The per-axis designs of a filter bank and its velocity measurement model."""

    axes: tuple[AxisDesign, ...]
    velocity: VelocityModel = VelocityModel.DOPPLER

    def __post_init__(self) -> None:
        if not self.axes:
            raise ModelError("a filter bank needs at least one axis")
        if len({a.n_states for a in self.axes}) != 1:
            raise ModelError("all axes of a bank must have the same state size")

    @property
    def n_axes(self) -> int:
        """Number of axes (3 for east/north/up)."""
        return len(self.axes)

    @property
    def n_per_axis(self) -> int:
        """States per axis (2 or 4)."""
        return self.axes[0].n_states

    @property
    def n_states(self) -> int:
        """Dense state size N = axes * states per axis."""
        return self.n_axes * self.n_per_axis

    @property
    def n_meas(self) -> int:
        """Measurement rows m = 2 per axis (position, velocity)."""
        return 2 * self.n_axes

    @property
    def augmented(self) -> bool:
        """True when the axes carry the error state u."""
        return self.n_per_axis == 4

    @cached_property
    def H(self) -> FloatArray:
        """Dense measurement matrix (m x N), block diagonal over axes."""
        n = self.n_per_axis
        h = np.zeros((self.n_meas, self.n_states))
        for a, axis in enumerate(self.axes):
            h[2 * a : 2 * a + 2, a * n : a * n + n] = axis.measurement_matrix(self.velocity)
        return h

    @cached_property
    def position_index(self) -> NDArray[np.intp]:
        """Dense indices of each axis's position state x (axes,)."""
        return np.arange(self.n_axes) * self.n_per_axis

    @cached_property
    def error_index(self) -> NDArray[np.intp]:
        """Dense indices of each axis's error state u (axes,); empty for a standard bank."""
        if not self.augmented:
            return np.zeros(0, dtype=np.intp)
        return np.arange(self.n_axes) * self.n_per_axis + 2

    def axis_slice(self, axis: int) -> slice:
        """Dense state slice of one axis."""
        n = self.n_per_axis
        return slice(axis * n, axis * n + n)

    def transition(self, dt_s: float) -> tuple[FloatArray, FloatArray]:
        """Dense (Phi, Q) over ``dt_s`` (N x N each, block diagonal)."""
        n = self.n_per_axis
        phi = np.zeros((self.n_states, self.n_states))
        q = np.zeros_like(phi)
        for a, axis in enumerate(self.axes):
            pa, qa = axis.transition(dt_s)
            phi[a * n : a * n + n, a * n : a * n + n] = pa
            q[a * n : a * n + n, a * n : a * n + n] = qa
        return phi, q

    def prior(self, position_m: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """Dense (x0, P0) of :meth:`AxisDesign.prior` for every axis."""
        x0 = np.zeros(self.n_states)
        p0 = np.zeros((self.n_states, self.n_states))
        for a, axis in enumerate(self.axes):
            xa, pa = axis.prior(0.0 if position_m is None else float(position_m[a]))
            s = self.axis_slice(a)
            x0[s] = xa
            p0[s, s] = pa
        return x0, p0
