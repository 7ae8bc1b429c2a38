"""The linear Kalman filter bank: online steps and data-independent gain schedules.

The recursion is MODEL.md section 5 (the paper's "extended" filter is linear):

    P(k|k-1) = Phi P(k-1) Phi^T + Q
    K(k)     = P(k|k-1) H^T (H P(k|k-1) H^T + R)^-1
    X(k)     = Phi X(k-1) + K(k) (Y(k) - H Phi X(k-1))
    P(k)     = (I - K H) P(k|k-1) (I - K H)^T + K R K^T      (Joseph form)

on the dense stacked state of :class:`~markovgps.core.design.BankDesign`.

Missing measurements (no velocity, a 2-D fix without height) are exact: their
rows of H are zeroed, so they get zero gain and add nothing to S beyond a
placeholder variance. R is diagonal; its per-epoch values come from the caller
(see :func:`markovgps.core.measurement.white_variances`).

Two ways to run it:

* :class:`KalmanBank` - online, one epoch at a time, any dt (exact
  rediscretisation with a cache for repeated dt), an innovation gate and
  re-initialisation after an outage. When dt, R and the set of measured rows
  repeat and P has converged, the covariance recursion is skipped: the step is
  then two matrix-vector products with the cached steady-state gain.
* :func:`gain_schedule` + :func:`run_schedule` - the gains do not depend on the
  data, so for a known sequence of dt and R they are computed once and applied
  to any number of data sets at once (simulation, recorded sessions).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .chi2 import chi2_quantile
from .design import BankDesign
from .errors import ModelError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Placeholder variance of a measurement row that is absent (its H row is zero).
_ABSENT_VAR = 1.0


def predict(
    phi: FloatArray, q: FloatArray, x: FloatArray, P: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Time update: (Phi x, Phi P Phi^T + Q)."""
    return phi @ x, phi @ P @ phi.T + q


def update(
    x_pred: FloatArray,
    P_pred: FloatArray,
    H: FloatArray,
    z: FloatArray,
    r: FloatArray,
    active: BoolArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, float]:
    """Measurement update in Joseph form.

    ``z`` (m,) measurement, ``r`` (m,) white-noise variances, ``active`` (m,)
    which rows were measured. Returns (x, P, K, innovation, nis); the
    innovation is zero on absent rows and ``nis`` = y^T S^-1 y over the active
    rows.
    """
    Hm = H * active[:, None]
    rm = np.where(active, r, _ABSENT_VAR)
    y = np.where(active, z - Hm @ x_pred, 0.0)
    PHt = P_pred @ Hm.T
    S = Hm @ PHt
    S[np.diag_indices_from(S)] += rm
    sol = np.linalg.solve(S, np.column_stack((PHt.T, y)))
    K = sol[:, :-1].T
    nis = float(y @ sol[:, -1])
    x = x_pred + K @ y
    ikh = np.eye(P_pred.shape[0]) - K @ Hm
    P = ikh @ P_pred @ ikh.T + (K * rm) @ K.T
    return x, 0.5 * (P + P.T), K, y, nis


@dataclass(frozen=True, slots=True)
class StepReport:
    """What one online step did.

    ``innovation`` (m,) is measurement minus prediction (zero on absent rows),
    ``nis`` its normalised square y^T S^-1 y with ``dof`` active rows,
    ``accepted`` False when the gate rejected the epoch (prediction only),
    ``reinitialised`` True when an outage or a reset restarted the filter.
    """

    innovation: FloatArray
    nis: float
    dof: int
    accepted: bool
    reinitialised: bool


@dataclass(frozen=True, slots=True)
class _Steady:
    """Cached steady-state step for one (dt, R, active rows) key."""

    A: FloatArray  # (I - K H) Phi
    K: FloatArray
    C: FloatArray  # H Phi
    S_inv: FloatArray
    P: FloatArray


class KalmanBank:
    """Online filter over a :class:`BankDesign`: one :meth:`step` per epoch.

    ``gate_probability`` is the chi-square probability of the innovation gate
    (``None`` disables it); a rejected epoch is counted in :attr:`rejected` and
    only predicted. ``outage_limit_s``: a dt longer than this re-initialises the
    filter (counted in :attr:`reinitialisations`). ``steady_rtol``: relative
    change of P between two identical steps below which P counts as converged
    and the fast path takes over.
    """

    def __init__(
        self,
        design: BankDesign,
        *,
        gate_probability: float | None = None,
        outage_limit_s: float = math.inf,
        steady_rtol: float = 1e-10,
        cache_size: int = 32,
    ) -> None:
        self.design = design
        self.gate_probability = gate_probability
        self.outage_limit_s = outage_limit_s
        self.steady_rtol = steady_rtol
        self._cache_size = cache_size
        self._transitions: dict[float, tuple[FloatArray, FloatArray]] = {}
        self._H = design.H
        self._m = design.n_meas
        self.x, self.P = design.prior()
        self.started = False
        self.epochs = 0
        self.rejected = 0
        self.reinitialisations = 0
        self._last_key: tuple[float, bytes, bytes] | None = None
        self._steady_key: tuple[float, bytes, bytes] | None = None
        self._steady: _Steady | None = None

    # -- state management -------------------------------------------------
    def reset(self, position_m: FloatArray | None = None) -> None:
        """Restart from the prior (diffuse position centred on ``position_m`` (axes,))."""
        self.x, self.P = self.design.prior(position_m)
        self._last_key = self._steady_key = None
        self._steady = None

    def reset_error_state(self) -> None:
        """Forget the correlated error: u, u' back to their stationary prior, uncorrelated.

        For a change of fix quality (autonomous -> DGPS -> RTK), whose error
        process is a different one. The position keeps its estimate but takes
        back the uncertainty it had lent to u.
        """
        if not self.design.augmented:
            return
        n = self.design.n_per_axis
        for a, axis in enumerate(self.design.axes):
            assert axis.error is not None
            s = slice(a * n + 2, a * n + 4)
            x0 = a * n
            # the position estimate x was y - u; move u's estimate and variance into x
            self.x[x0] += self.x[s.start]
            self.P[x0, x0] += self.P[s.start, s.start] + 2.0 * self.P[x0, s.start]
            self.x[s] = 0.0
            self.P[s, :] = 0.0
            self.P[:, s] = 0.0
            self.P[s, s] = axis.error.stationary_covariance
        self._last_key = self._steady_key = None
        self._steady = None

    def transition(self, dt_s: float) -> tuple[FloatArray, FloatArray]:
        """Dense (Phi, Q) for ``dt_s``, from a small cache keyed on dt rounded to 1 us."""
        key = round(dt_s, 6)
        hit = self._transitions.get(key)
        if hit is None:
            if len(self._transitions) >= self._cache_size:
                self._transitions.pop(next(iter(self._transitions)))
            hit = self.design.transition(key)
            self._transitions[key] = hit
        return hit

    # -- the step -----------------------------------------------------------
    def step(self, dt_s: float, z: FloatArray, r: FloatArray) -> StepReport:
        """One epoch: predict over ``dt_s`` and update with ``z`` (m,), NaN where absent.

        ``r`` (m,) are the white-noise variances of the rows (m^2, m^2/s^2).
        The first step after construction or a reset does no prediction.
        """
        active = ~np.isnan(z)
        reinit = False
        if not self.started:
            self.started = True
            dt_s = 0.0
        elif dt_s > self.outage_limit_s:
            self.reset()
            self.reinitialisations += 1
            reinit = True
            dt_s = 0.0
        self.epochs += 1
        if dt_s <= 0.0:
            return self._general(None, z, r, active, reinit)
        key = (round(dt_s, 6), r.tobytes(), active.tobytes())
        if key == self._steady_key and self._steady is not None:
            return self._fast(self._steady, z, active)
        return self._general(key, z, r, active, reinit)

    def _gate_ok(self, nis: float, dof: int) -> bool:
        if self.gate_probability is None or dof == 0:
            return True
        return nis <= chi2_quantile(self.gate_probability, dof)

    def _fast(self, st: _Steady, z: FloatArray, active: BoolArray) -> StepReport:
        zz = np.where(active, z, 0.0)
        y = np.where(active, zz - st.C @ self.x, 0.0)
        nis = float(y @ st.S_inv @ y)
        dof = int(active.sum())
        if self._gate_ok(nis, dof):
            self.x = st.A @ self.x + st.K @ zz
            return StepReport(y, nis, dof, True, False)
        # rejected: predict only; P leaves the steady state
        phi, q = self.transition(self._steady_key[0] if self._steady_key else 0.0)
        self.x, self.P = predict(phi, q, self.x, st.P)
        self._steady_key = self._last_key = None
        self._steady = None
        self.rejected += 1
        return StepReport(y, nis, dof, False, False)

    def _general(
        self,
        key: tuple[float, bytes, bytes] | None,
        z: FloatArray,
        r: FloatArray,
        active: BoolArray,
        reinit: bool,
    ) -> StepReport:
        if key is None:
            phi = np.eye(self.design.n_states)
            x_pred, P_pred = self.x, self.P
        else:
            phi, q = self.transition(key[0])
            x_pred, P_pred = predict(phi, q, self.x, self.P)
        x, P, K, y, nis = update(x_pred, P_pred, self._H, z, r, active)
        dof = int(active.sum())
        if not self._gate_ok(nis, dof):
            self.x, self.P = x_pred, P_pred
            self.rejected += 1
            self._last_key = None
            return StepReport(y, nis, dof, False, reinit)
        converged = (
            key is not None
            and key == self._last_key
            and float(np.max(np.abs(P - self.P))) <= self.steady_rtol * float(np.max(np.abs(P)))
        )
        self.x, self.P = x, P
        self._last_key = key
        if converged:
            Hm = self._H * active[:, None]
            rm = np.where(active, r, _ABSENT_VAR)
            S = Hm @ P_pred @ Hm.T + np.diag(rm)
            self._steady_key = key
            self._steady = _Steady(
                A=(np.eye(self.design.n_states) - K @ Hm) @ phi,
                K=K,
                C=Hm @ phi,
                S_inv=np.linalg.inv(S),
                P=P,
            )
        return StepReport(y, nis, dof, True, reinit)

    # -- read-outs ------------------------------------------------------------
    @property
    def position_m(self) -> FloatArray:
        """Estimated antenna position per axis (axes,), metres in the filter's frame."""
        return self.x[self.design.position_index]

    @property
    def position_var_m2(self) -> FloatArray:
        """The filter's own variance of each axis's position (axes,)."""
        i = self.design.position_index
        return self.P[i, i]

    @property
    def error_m(self) -> FloatArray:
        """Estimated correlated receiver error u per axis (axes,); empty for a standard bank."""
        return self.x[self.design.error_index]


# --------------------------------------------------------------------------
# Data-independent gain schedules
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class GainSchedule:
    """Gains and covariances of a filter over a known sequence of epochs.

    Shapes: ``phi`` (T, N, N) (identity at epoch 0: no prediction), ``K`` (T, N, m),
    ``P_pred`` and ``P_filt`` (T, N, N), ``active`` (T, m).
    """

    design: BankDesign
    phi: FloatArray
    K: FloatArray
    P_pred: FloatArray
    P_filt: FloatArray
    active: BoolArray
    x0: FloatArray

    @property
    def epochs(self) -> int:
        """T."""
        return int(self.K.shape[0])


def gain_schedule(
    design: BankDesign,
    dt_s: FloatArray,
    r: FloatArray,
    active: BoolArray | None = None,
) -> GainSchedule:
    """Run the covariance recursion for epochs with intervals ``dt_s`` (T,) and variances ``r``.

    ``dt_s[0]`` is ignored (epoch 0 starts from the prior); ``r`` is (m,) or
    (T, m); ``active`` (T, m) marks measured rows (all when ``None``).
    """
    T = int(dt_s.shape[0])
    if T == 0:
        raise ModelError("a gain schedule needs at least one epoch")
    N, m = design.n_states, design.n_meas
    r_t = np.broadcast_to(np.asarray(r, dtype=np.float64), (T, m))
    act = np.ones((T, m), dtype=bool) if active is None else np.asarray(active, dtype=bool)
    x0, P = design.prior()
    phis = np.empty((T, N, N))
    Ks = np.empty((T, N, m))
    P_pred = np.empty((T, N, N))
    P_filt = np.empty((T, N, N))
    transitions: dict[float, tuple[FloatArray, FloatArray]] = {}
    eye = np.eye(N)
    H = design.H
    last_rows: tuple[bytes, bytes] | None = None
    Hm = HmT = rm = H
    for k in range(T):
        if k == 0:
            phi = eye
            Pp = P
        else:
            key = round(float(dt_s[k]), 6)
            if key not in transitions:
                transitions[key] = design.transition(key)
            phi, q = transitions[key]
            Pp = phi @ P @ phi.T + q
        rows = (act[k].tobytes(), r_t[k].tobytes())
        if rows != last_rows:
            Hm = H * act[k][:, None]
            HmT = Hm.T.copy()
            rm = np.where(act[k], r_t[k], _ABSENT_VAR)
            last_rows = rows
        PHt = Pp @ HmT
        S = Hm @ PHt
        S.flat[:: m + 1] += rm
        K = np.linalg.solve(S, PHt.T).T
        ikh = eye - K @ Hm
        P = ikh @ Pp @ ikh.T + (K * rm) @ K.T
        P = 0.5 * (P + P.T)
        phis[k], Ks[k], P_pred[k], P_filt[k] = phi, K, Pp, P
    return GainSchedule(design, phis, Ks, P_pred, P_filt, act, x0)


def run_schedule(schedule: GainSchedule, z: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Filter data sets ``z`` (..., T, m) with a precomputed schedule.

    Returns (x_pred, x_filt), each (..., T, N). Absent rows of ``z`` may hold
    anything (NaN included): their gain is zero.
    """
    H = schedule.design.H
    zz = np.where(schedule.active, np.nan_to_num(z), 0.0)
    batch = zz.shape[:-2]
    T, N = schedule.epochs, schedule.design.n_states
    x_pred = np.empty((*batch, T, N))
    x_filt = np.empty((*batch, T, N))
    x = np.broadcast_to(schedule.x0, (*batch, N)).copy()
    for k in range(T):
        xp = x @ schedule.phi[k].T
        y = zz[..., k, :] - xp @ H.T
        x = xp + y @ schedule.K[k].T
        x_pred[..., k, :] = xp
        x_filt[..., k, :] = x
    return x_pred, x_filt
