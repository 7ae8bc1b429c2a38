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
(see :class:`markovgps.core.measurement.GstScaler`).

Two ways to run it:

* :class:`KalmanBank` - online, one epoch at a time, any dt (exact
  rediscretisation with a cache for repeated dt), an innovation gate and
  re-initialisation after an outage. When dt, R and the set of measured rows
  repeat and P has converged, the covariance recursion is skipped: the step is
  then one matrix-vector product with the cached steady-state gain (and a dot
  product for the gate).
* :func:`gain_schedule` + :func:`run_schedule` - the gains do not depend on the
  data, so for a known sequence of dt and R they are computed once and applied
  to any number of data sets at once (simulation, recorded sessions, the
  smoother). Runs of identical epochs take the closed form of
  :mod:`markovgps.core.riccati`, the rest exact steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.blas import ddot as _ddot
from scipy.linalg.blas import dgemm as _dgemm
from scipy.linalg.blas import dgemv as _dgemv
from scipy.linalg.lapack import dposv as _dposv

from .chi2 import chi2_quantile
from .design import BankDesign
from .errors import ModelError
from .riccati import (
    ABSENT_VAR,
    bank_run_covariances,
    covariance_step,
    epoch_spans,
    joseph_covariance,
)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: The Joseph update is symmetric up to rounding; it is re-symmetrised this often.
_SYMMETRISE_EVERY = 16


def _fortran_transition(design: BankDesign, dt_s: float) -> tuple[FloatArray, FloatArray]:
    """(Phi, Q) of ``design`` over ``dt_s`` in Fortran order (for the BLAS calls)."""
    phi, q = design.transition(dt_s)
    return np.asfortranarray(phi), np.asfortranarray(q)


class StepReport(NamedTuple):
    """What one online step did (an immutable value; a NamedTuple because it is made
    every epoch on the hot path).

    ``nis`` is the normalised innovation square y^T S^-1 y over the ``dof``
    measured rows; ``accepted`` is False when the gate rejected the epoch (it
    was only predicted); ``reinitialised`` True when an outage restarted the
    filter. :attr:`innovation` is y (m,), measurement minus prediction, zero on
    absent rows.
    """

    nis: float
    dof: int
    accepted: bool
    reinitialised: bool
    raw_innovation: FloatArray  # y; on the steady path the product, ending in L^-1 y (colour L)
    colour: FloatArray | None = None

    @property
    def innovation(self) -> FloatArray:
        """The innovation y (m,): measurement minus predicted measurement."""
        colour = self.colour
        if colour is None:
            return self.raw_innovation
        white = self.raw_innovation[-colour.shape[0] :]
        return np.asarray(colour @ white, dtype=np.float64)


def _blank_absent(v: FloatArray, st: _Steady) -> bool:
    """Zero the rows ``st`` takes as absent in the product vector ``v``; False when one of
    them holds a measurement (then the steady state does not apply)."""
    N = st.z_slot.start
    measured = False
    for i in st.absent:
        measured = measured or not math.isnan(v[N + i])
        v[N + i] = 0.0
    return not measured


#: ``tuple.__new__(StepReport, (...))`` makes a StepReport without NamedTuple's Python-level
#: ``__new__`` (0.3 us instead of 0.7 us, of the steady path's 2-3 us).
_new_report = tuple.__new__


@dataclass(frozen=True, slots=True)
class _Steady:
    """The cached steady-state step for one (dt, R, set of measured rows).

    ``absent`` are the rows without a measurement (their H rows are zero, so
    their gain is zero; z is set to 0 there before the product), ``dof`` the
    measured count. ``step`` @ [x; z] = [(I - K H) Phi x + K z; 0; L^-1 (z - H Phi x)], L the
    Cholesky factor of S: one product gives the new state and the whitened
    innovation, whose square norm is the NIS. The zero rows leave a slot for
    the next epoch's z, so that the product is also the next one's input
    vector ((N + 2m) x (N + m); BLAS reads the first N + m entries).
    """

    dt_s: float
    r_bytes: bytes
    absent: tuple[int, ...]
    dof: int
    z_slot: slice  # N .. N + m: where z goes in the product vector
    g_window: tuple[int, int, int, int, int]  # ddot's (n, offx, incx, offy, incy): L^-1 y
    step: FloatArray
    chol: FloatArray
    P: FloatArray
    threshold: float


class KalmanBank:
    """Online filter over a :class:`BankDesign`: one :meth:`step` per epoch.

    ``gate_probability`` is the chi-square probability of the innovation gate
    (``None`` disables it); a rejected epoch is counted in :attr:`rejected` and
    only predicted. ``outage_limit_s``: a dt longer than this re-initialises the
    filter (counted in :attr:`reinitialisations`). ``steady_rtol``: relative
    change of P between two identical steps below which P counts as converged
    and the steady path takes over (P then stays at its converged value).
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
        self._H = np.asfortranarray(design.H)
        self._eye = np.eye(design.n_states, order="F")
        self._m = design.n_meas
        self._N = design.n_states
        self._thresholds = [self._threshold(d) for d in range(self._m + 1)]
        # work buffers of _update: [H P_pred | y], and R as a matrix (its diagonal is a view)
        self._rhs = np.zeros((self._m, self._N + 1), order="F")
        self._r_full = np.zeros((self._m, self._m), order="F")
        self._r_diag = self._r_full.ravel(order="K")[:: self._m + 1]
        self._since_symmetrised = 0
        self._x, self.P = design.prior()
        self.P = np.asfortranarray(self.P)
        self.started = False
        self.epochs = 0
        self.rejected = 0
        self.reinitialisations = 0
        self._last_key: tuple[float, bytes, bytes] | None = None
        # H with the rows of an absent-measurement pattern zeroed, and the measured count
        self._masked: dict[bytes, tuple[FloatArray, int]] = {}
        self._steady: _Steady | None = None
        self._steady_v = np.zeros(0)  # the steady path's product vector (see _Steady)

    # -- state management -------------------------------------------------
    def reset(self, position_m: FloatArray | None = None) -> None:
        """Restart from the prior (diffuse position centred on ``position_m`` (axes,))."""
        self._leave_steady()
        self._x, self.P = self.design.prior(position_m)
        self._last_key = None
        self.started = False

    def start_from(self, x: FloatArray, P: FloatArray) -> None:
        """Take (``x`` (N,), ``P`` (N, N)) as the prior of the next epoch, which then only
        updates (no prediction): a saved state already predicted to that epoch."""
        self._leave_steady()
        self._x = np.array(x, dtype=np.float64)
        self.P = np.asfortranarray(P, dtype=np.float64)
        self._last_key = None
        self.started = False

    def shift_position(self, delta_m: FloatArray) -> None:
        """Add ``delta_m`` (axes,) to the position estimates (a change of the frame's origin)."""
        self._leave_steady()
        self._x[self.design.position_index] += delta_m

    def reset_error_state(self) -> None:
        """Forget the correlated error: u, u' back to their stationary prior, uncorrelated.

        For a change of fix quality (autonomous -> DGPS -> RTK), whose error is
        a different process. The estimate of the antenna's true position and
        its variance are kept: they do not depend on which error the receiver
        happens to have; only the error state and its correlations restart.
        """
        if not self.design.augmented:
            return
        self._leave_steady()
        n = self.design.n_per_axis
        for a, axis in enumerate(self.design.axes):
            assert axis.error is not None
            s = slice(a * n + 2, a * n + 4)
            self._x[s] = 0.0
            self.P[s, :] = 0.0
            self.P[:, s] = 0.0
            self.P[s, s] = axis.error.stationary_covariance
        self._last_key = None

    def _leave_steady(self) -> None:
        st = self._steady
        if st is not None:
            self._x = np.array(self._steady_v[: self._N])
            self.P = st.P.copy()
            self._steady = None

    def transition(self, dt_s: float) -> tuple[FloatArray, FloatArray]:
        """Dense (Phi, Q) for ``dt_s`` (Fortran order), from a small cache.

        dt is rounded to 1 us for the discretisation, so receiver time tags that
        differ in the last bits share an entry; the cache is also keyed on the
        exact value, so a repeated dt costs one dictionary look-up.
        """
        hit = self._transitions.get(dt_s)
        if hit is None:
            key = round(dt_s, 6)
            hit = self._transitions.get(key)
            if hit is None:
                hit = _fortran_transition(self.design, key)
            if len(self._transitions) >= 2 * self._cache_size:
                self._transitions.pop(next(iter(self._transitions)))
            self._transitions[key] = self._transitions[dt_s] = hit
        return hit

    def _threshold(self, dof: int) -> float:
        if self.gate_probability is None or dof == 0:
            return math.inf
        return chi2_quantile(self.gate_probability, dof)

    # -- the step -----------------------------------------------------------
    def step(self, dt_s: float, z: FloatArray, r: FloatArray) -> StepReport:
        """One epoch: predict over ``dt_s`` and update with ``z`` (m,), NaN where absent.

        ``r`` (m,) are the white-noise variances of the rows (m^2, m^2/s^2).
        The first step after construction or a reset does no prediction.
        """
        st = self._steady
        if st is not None and dt_s == st.dt_s and r.tobytes() == st.r_bytes:
            v = self._steady_v  # the last product: [x; slot; L^-1 y]
            v[st.z_slot] = z
            if not st.absent or _blank_absent(v, st):
                out = _dgemv(1.0, st.step, v)
                nis: float = _ddot(out, out, *st.g_window)  # |L^-1 y|^2, without a slice
                if nis <= st.threshold:
                    self.epochs += 1
                    self._steady_v = out  # x is its head (the property): nothing is copied
                    return _new_report(StepReport, (nis, st.dof, True, False, out, st.chol))
            # another row is absent (NaN) or present, or a gate rejection: the general path
            self._leave_steady()
        return self._step_general(dt_s, z, r)

    def _step_general(self, dt_s: float, z: FloatArray, r: FloatArray) -> StepReport:
        # BLAS is called directly (scipy.linalg.blas): at 12 states a call's overhead is the
        # cost, and dgemm/dgemv fuse the additions (beta * C) that numpy would do apart.
        # All matrices are kept in Fortran order, so that nothing is copied on the way.
        reinit = False
        if not self.started:
            self.started = True
            dt_s = 0.0
        elif dt_s > self.outage_limit_s:
            self.reset()
            self.started = True
            self.reinitialisations += 1
            reinit = True
            dt_s = 0.0
        self.epochs += 1
        if dt_s > 0.0:
            hit = self._transitions.get(dt_s)
            phi, q = self.transition(dt_s) if hit is None else hit
            x_pred = _dgemv(1.0, phi, self._x)
            P_pred = _dgemm(1.0, _dgemm(1.0, phi, self.P), phi, 1.0, q, 0, 1)
        else:
            phi, x_pred, P_pred = self._eye, self._x, self.P
        H, rm, dof, rows = self._H, r, self._m, b""
        if math.isnan(_ddot(z, z)):  # some rows are absent: their H rows are zeroed
            active = ~np.isnan(z)
            rows = active.tobytes()
            masked = self._masked.get(rows)
            if masked is None:
                if len(self._masked) >= self._cache_size:
                    self._masked.pop(next(iter(self._masked)))
                masked = (np.asfortranarray(self._H * active[:, None]), int(active.sum()))
                self._masked[rows] = masked
            H, dof = masked
            rm = np.where(active, r, ABSENT_VAR)
            z = np.where(active, z, 0.0)
        if dof == 0:  # nothing measured: the prediction is the estimate
            self._x, self.P = x_pred, P_pred
            self._last_key = None
            return StepReport(0.0, 0, True, reinit, np.zeros(self._m))
        up = self._update(x_pred, P_pred, H, z, rm)
        if up is None or not up[4] <= self._thresholds[dof]:
            nis = math.nan if up is None else up[4]
            y = np.zeros(self._m) if up is None else up[3]
            self._x, self.P = x_pred, P_pred
            self.rejected += 1
            self._last_key = None
            return StepReport(nis, dof, False, reinit, y)
        KT, HP, chol, y, nis = up
        x = _dgemv(1.0, KT, y, 1.0, x_pred, 0, 1, 0, 1, 1)  # x_pred + K y (trans=1)
        # the Joseph form (core/riccati.py); R K^T with R as a matrix, from _update
        P = joseph_covariance(P_pred, KT, HP, H, _dgemm(1.0, self._r_full, KT))
        self._since_symmetrised += 1
        if self._since_symmetrised >= _SYMMETRISE_EVERY:
            P += P.T  # numpy buffers the overlapping operands
            P *= 0.5
            self._since_symmetrised = 0
        key: tuple[float, bytes, bytes] | None = None
        if dt_s > 0.0:
            key = (dt_s, r.tobytes(), rows)
            if key == self._last_key:
                change = float(np.abs(P - self.P).max())
                if change <= self.steady_rtol * float(np.abs(P).max()):
                    P = np.asfortranarray(0.5 * (P + P.T))
                    self._enter_steady(dt_s, r, phi, KT.T, H, chol, P, x, dof)
                    return StepReport(nis, dof, True, reinit, y)
        self._x = x
        self.P = P
        self._last_key = key
        return _new_report(StepReport, (nis, dof, True, reinit, y, None))

    def _update(
        self, x_pred: FloatArray, P_pred: FloatArray, H: FloatArray, z: FloatArray, r: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, float] | None:
        """(K^T, H P_pred, Cholesky factor of S, innovation y, NIS), or None when the NIS is NaN.

        H P_pred is a view of a buffer that the next call overwrites.
        """
        N = self._N
        # rhs = [H P_pred | y] (m x (N+1), Fortran order): one solve gives K^T and S^-1 y
        rhs = self._rhs
        HP = _dgemm(1.0, H, P_pred, 0.0, rhs[:, :N], 0, 0, 1)  # written into rhs
        self._r_diag[:] = r
        S = _dgemm(1.0, HP, H, 1.0, self._r_full, 0, 1)  # H P H^T + R (c is copied)
        y = _dgemv(-1.0, H, x_pred, 1.0, z)
        rhs[:, N] = y
        chol, sol, info = _dposv(S, rhs, 1, 1)  # lower, overwrite_a; rhs is kept
        if info != 0:  # S not positive definite: NaN in the data, or a broken P
            return None
        nis: float = _ddot(y, sol[:, N])
        if math.isnan(nis):
            return None
        return sol[:, :N], HP, chol, y, nis

    def _enter_steady(
        self,
        dt_s: float,
        r: FloatArray,
        phi: FloatArray,
        K: FloatArray,
        H: FloatArray,
        chol: FloatArray,
        P: FloatArray,
        x: FloatArray,
        dof: int,
    ) -> None:
        N, m = self.design.n_states, self._m
        C = np.dot(H, phi)
        chol = np.tril(chol)
        l_inv = np.linalg.inv(chol)
        big = np.zeros((N + 2 * m, N + m), order="F")
        big[:N, :N] = np.dot(self._eye - np.dot(K, H), phi)
        big[:N, N:] = K
        big[N + m :, :N] = -np.dot(l_inv, C)
        big[N + m :, N:] = l_inv
        self.P = P
        absent = tuple(int(i) for i in np.flatnonzero(~H.any(axis=1)))
        self._steady = _Steady(
            dt_s, r.tobytes(), absent, dof, slice(N, N + m), (m, N + m, 1, N + m, 1), big,
            chol, P, self._threshold(dof),
        )  # fmt: skip
        self._last_key = None
        self._steady_v = np.zeros(N + 2 * m)
        self._steady_v[:N] = x

    # -- read-outs ------------------------------------------------------------
    @property
    def x(self) -> FloatArray:
        """The state estimate (N,); on the steady path a view of the last product."""
        return self._steady_v[: self._N] if self._steady is not None else self._x

    @x.setter
    def x(self, value: FloatArray) -> None:
        if self._steady is not None:
            self._steady_v[: self._N] = value
        else:
            self._x = np.asarray(value, dtype=np.float64)

    @property
    def steady(self) -> bool:
        """True while the cached steady-state step is in use."""
        return self._steady is not None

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
    (T, m); ``active`` (T, m) marks measured rows (all when ``None``). A run of at
    least :data:`~markovgps.core.riccati.MIN_CLOSED_RUN` identical epochs (dt, R, all rows) is
    computed at once
    (:func:`~markovgps.core.riccati.bank_run_covariances`), the other epochs by
    :func:`~markovgps.core.riccati.covariance_step`.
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
    for span in epoch_spans(design, np.asarray(dt_s, dtype=np.float64), r_t, act):
        k, end = span.start, span.end
        phis[k:end] = span.phi
        if span.run:
            run = bank_run_covariances(design, span.phi, span.q, span.r, P, end - k)
            if run is not None:  # the whole run at once (core/riccati.py)
                Ks[k:end], P_pred[k:end], P_filt[k:end] = run
                P = P_filt[end - 1]
                continue
        for j in range(k, end):
            Ks[j], P_pred[j], P = covariance_step(span.phi, span.q, P, span.H, span.r)
            P_filt[j] = P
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
