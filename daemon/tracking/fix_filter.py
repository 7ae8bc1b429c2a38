"""The online filter as the daemon runs it: epochs in, smoothed fixes out.

:class:`FixFilter` owns the local frame, the estimator and the policies
around it.

**Two engines**, chosen once from the configuration (tracking/build.py):

* the robust tracker (core/tracker.py) serves whenever the error model is
  configured or calibrated (``filter.error.source`` other than ``"adaptive"``):
  the default. Real receivers do not follow any one model (vehicles brake at
  8 m/s^2, Doppler and position outliers, error steps, standing still), so it is
  driven by the Doppler velocity, updates each row robustly (Huber), detects
  standing still and model breaks, and confirms a restart by two agreeing fixes;
  its per-row counters go into the MARKOVGPS report.
* the Kalman bank (core/kalman.py, MODEL.md) serves the self-calibrating path
  (``source = "adaptive"``, core/adaptive.py: its learned models, their swaps and
  the saved learning state are defined on the bank's augmented state) and any
  caller that builds a FixFilter without a tracker design, such as the
  model-matched simulation studies, where the bank is the exact optimum and the
  gate (``gate_probability``, ``reject_streak_reset``) is its outlier policy.

Both take the same measurement rows and R, and both record their forward pass
for ``replay --smooth``. Per epoch it turns the receiver's fix into the bank's measurement
(east/north/up position and velocity in a local frame), steps the filter and
returns a :class:`SmoothedFix`: the epoch with the filter's position and
velocity in place of the receiver's, the covariance, and the filter's own
state for the MARKOVGPS extension report.

Policies (each counted in :class:`FilterCounters`):

* **Frame**: local east/north/up at the first good fix (or a configured
  point); after the estimate has moved more than ``reanchor_distance_m`` from
  it, the frame is re-anchored at the current estimate (the state's position
  is moved with it; the rotation between the two frames, 0.1 degree per
  10 km, is neglected for velocity and error states).
* **Velocity**: the receiver's ENU velocity when it gives one, else speed and
  track (and climb) turned into east/north/up; missing parts are absent rows. A
  velocity that the data show to be the receiver's own fix difference, not a Doppler
  velocity (core/velocity_source.py), is set aside: all three rows absent while that
  verdict holds (``velocity_set_aside``), except under the paper's velocity model, whose
  velocity carries the error's rate by definition.
* **2-D fixes**: the vertical rows are absent, so a held altitude never feeds
  the vertical filter. **No fix**: the filter only predicts.
* **2-D to 3-D**: the first 3-D fixes after 2-D ones (a held altitude) are a new
  solution, often tens of metres from the last 2-D fix; the tracker's estimate then
  awaits confirmation as at a start (core/tracker.py: an outlying fix starts it again).
* **Fix quality**: when the receiver's quality class changes (autonomous,
  DGPS, RTK) the error state is re-initialised (``reset_on_quality_change``):
  a different correction mode is a different error process. RTK fixes pass
  through unsmoothed (``rtk_passthrough``): their error is centimetres, not
  the metre-level process the model describes.
* **Gate**: after ``reject_streak_reset`` consecutive rejected epochs the
  error state restarts; after twice as many the whole filter restarts from the
  next fix. A stuck filter therefore recovers instead of locking out.
* **Gaps**: any dt is exact; a gap longer than ``outage_limit_s`` (or than twice the
  receiver's own interval, where that is longer: a 30 s RINEX session) restarts the
  filter (the bank does this). **Time running backwards**: an epoch no
  later than the last one is stale (a repeat, or out of order) and passes raw
  (``out_of_order``); a step back of more than ``outage_limit_s`` is a reset of
  the receiver's clock (or a replay starting its next pass), and the filter
  restarts from that epoch (``clock_resets``), as after an outage. With the robust
  tracker, an epoch whose time tag jumped (ahead beyond ``outage_limit_s``, or back) is
  held until the next epoch confirms the new time base (``time_rejects``): a bad date must
  not restart the filter at a bad fix. A held epoch is served as the last estimate only
  where that estimate, predicted over the jump, is still as good as a fix (a static
  model's position does not move); otherwise, a vehicle that may have driven on, it is
  served without a position (``NO_FIX``), never as a stale fix that looks good.
* **Unconfirmed estimates**: an epoch whose estimate rests on one fix that no other has
  confirmed yet (the tracker's start, a restart, or a fix after a gap that moved the
  estimate by more than ``break_sigma`` of the receiver's error: core/tracker.py) is served
  without a position too (``unconfirmed``): with one fix nobody can tell a receiver's bad
  first fix from a good one, and the next fix decides. After RTK fixes (passed through) the
  last of them decides instead: a first fix within ``confirm_m`` of it, moved on by its
  velocity, is served (an RTK receiver losing its fix for a moment gives no mode-1 epoch).
* **R**: the configured white variances, scaled per epoch by the receiver's
  GST figures relative to their own running level (core/measurement.py); for
  the robust tracker, the position rows' white variance is also at least the
  receiver's stated sigma^2 less the error state's variance
  (``stated_position_variances``): a receiver's own sigmas (a ``.pos`` file's
  sdn/sde/sdu, NMEA GST, a computed fix's covariance) are its error scale.
* **Self-calibration** (``filter.error.source = "adaptive"``): the error models
  are learned while the daemon runs (core/adaptive.py), starting from the
  configured ones; each change is logged, the learned models and their
  uncertainties go into the MARKOVGPS report (``model``) and are saved with the
  filter state. A change of fix quality restarts the learning too: the new
  correction mode is a different error process.
"""

from __future__ import annotations

import logging
import math
import statistics
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from markovgps.core.adaptive import AdaptiveConfig, AdaptiveFilter, LearnedModel
from markovgps.core.design import BankDesign, VelocityModel
from markovgps.core.errors import ModelError
from markovgps.core.frames import LocalFrame
from markovgps.core.kalman import KalmanBank, StepReport
from markovgps.core.measurement import GstScaler, stated_position_variances
from markovgps.core.tracker import (
    Tracker,
    TrackerCounters,
    TrackerDesign,
    TrackerForward,
    TrackerStep,
)
from markovgps.core.velocity_source import DerivedVelocityTest
from markovgps.daemon.tracking.fix import FilterReport, FilterStep, FixUncertainty, SmoothedFix
from markovgps.daemon.tracking.saved_state import SavedState, check_state
from markovgps.drivers.epoch import Epoch, FixMode, FixStatus, track_deg

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

_RTK = (FixStatus.RTK_FIXED, FixStatus.RTK_FLOAT)
STATE_VERSION = 1


def quality_class(status: FixStatus) -> str:
    """The error-process class of a fix status: 'autonomous', 'dgps' or 'rtk'."""
    if status in _RTK:
        return "rtk"
    if status is FixStatus.DGPS:
        return "dgps"
    return "autonomous"


@dataclass(frozen=True, slots=True)
class FilterSettings:
    """What :class:`FixFilter` needs beyond the bank design (see the module docstring)."""

    gate_probability: float | None = 0.9999
    outage_limit_s: float = 30.0
    reject_streak_reset: int = 10
    rtk_passthrough: bool = True
    reset_on_quality_change: bool = True
    reanchor_distance_m: float = 10_000.0
    reference: tuple[float, float, float] | None = None  # (lat_deg, lon_deg, alt_m), fixed frame


@dataclass
class FilterCounters:
    """What the filter did since start (cumulative)."""

    epochs: int = 0
    filtered: int = 0
    gated: int = 0
    passed_through: int = 0
    quality_resets: int = 0
    streak_resets: int = 0
    reanchors: int = 0
    out_of_order: int = 0
    clock_resets: int = 0
    #: epochs whose time tag jumped and that the next epochs did not confirm (held)
    time_rejects: int = 0
    #: epochs served without a position: their estimate rested on one fix that no other had
    #: confirmed yet (a start, or one fix that moved it far: core/tracker.py)
    unconfirmed: int = 0
    restored: bool = False
    #: the robust tracker's own counters (core/tracker.py; its object, not a copy): rows
    #: down-weighted and rejected, model breaks, standing still. None with the Kalman bank.
    robust: TrackerCounters | None = None
    #: the derived-velocity test (core/velocity_source.py; its object), None where not asked
    velocity: DerivedVelocityTest | None = None

    @property
    def velocity_set_aside(self) -> int:
        """Epochs whose velocity was set aside as the fix's own difference (no Doppler)."""
        return 0 if self.velocity is None else self.velocity.derived_epochs

    @property
    def downweighted(self) -> int:
        """Rows the tracker down-weighted, position and velocity (0 without a tracker)."""
        r = self.robust
        return 0 if r is None else r.downweighted_position + r.downweighted_velocity

    @property
    def rejected_rows(self) -> int:
        """Rows the tracker rejected, position and velocity (0 without a tracker)."""
        r = self.robust
        return 0 if r is None else r.rejected_position + r.rejected_velocity

    @property
    def error_resets(self) -> int:
        return 0 if self.robust is None else self.robust.error_resets

    @property
    def reinits(self) -> int:
        return 0 if self.robust is None else self.robust.reinits

    @property
    def still_epochs(self) -> int:
        return 0 if self.robust is None else self.robust.still_epochs

    def summary(self) -> str:
        """One line of what the filter did, for the replay and evaluate commands."""
        parts = [
            f"{self.filtered} filtered",
            f"{self.gated} gated",
            f"{self.passed_through} passed through (RTK)",
            f"{self.quality_resets} quality resets",
            f"{self.streak_resets} gate-streak resets",
            f"{self.reanchors} re-anchors",
            f"{self.out_of_order} out of order",
            f"{self.clock_resets} clock resets",
            f"{self.time_rejects} held for their time tag",
        ]
        if self.robust is not None:
            parts += [
                f"{self.unconfirmed} withheld unconfirmed",
                f"{self.downweighted} rows down-weighted",
                f"{self.rejected_rows} rows rejected",
                f"{self.error_resets} error resets",
                f"{self.reinits} re-initialisations",
                f"{self.still_epochs} standing still",
                f"{self.velocity_set_aside} velocities set aside",
            ]
        return "filter: " + ", ".join(parts)


class FixFilter:
    """Epoch-by-epoch smoothing; see the module docstring for the policies."""

    def __init__(
        self,
        design: BankDesign,
        scaler: GstScaler,
        settings: FilterSettings,
        adaptive: AdaptiveConfig | None = None,
        tracker: TrackerDesign | None = None,
    ) -> None:
        if design.n_axes != 3:
            raise ValueError("the daemon filters three axes: east, north, up")
        self.design = design
        self.scaler = scaler
        self.settings = settings
        self.adaptive_config = adaptive
        self._bank_options = {
            "gate_probability": settings.gate_probability,
            "outage_limit_s": settings.outage_limit_s,
        }
        self.tracker_design = tracker if adaptive is None else None
        #: the modelled error's variance per axis (m^2), for the stated-sigma rule of R
        self._error_var_m2 = (
            None
            if self.tracker_design is None
            else tuple(e.variance_m2 for e in self.tracker_design.error)
        )
        self.engine: KalmanBank | AdaptiveFilter | Tracker
        if self.tracker_design is not None:
            self.engine = Tracker(self.tracker_design, outage_limit_s=settings.outage_limit_s)
        elif adaptive is None:
            self.engine = KalmanBank(design, **self._bank_options)  # type: ignore[arg-type]
        else:
            self.engine = AdaptiveFilter(design, adaptive, **self._bank_options)  # type: ignore[arg-type]
        self._swaps_logged = 0
        #: is the receiver's velocity a Doppler velocity? (core/velocity_source.py; not asked
        #: under the paper's velocity model, where the velocity carries the error's rate)
        self.velocity_test: DerivedVelocityTest | None = (
            DerivedVelocityTest()
            if self.tracker_design is not None or design.velocity is VelocityModel.DOPPLER
            else None
        )
        self.frame: LocalFrame | None = (
            LocalFrame(*settings.reference) if settings.reference is not None else None
        )
        self.counters = FilterCounters(
            robust=self.engine.counters if isinstance(self.engine, Tracker) else None,
            velocity=self.velocity_test,
        )
        self.last_time_s: float | None = None
        self._quality: str | None = None
        self._mode: FixMode | None = None
        self._streak = 0
        self._restore: tuple[SavedState, float, float, str] | None = None
        #: Called with every Kalman step as it was fed to the engine (``replay --smooth``).
        self.on_step: Callable[[FilterStep], None] | None = None
        self._resets_at_step = 0
        # the receiver's last intervals between epochs (s) and the last epoch's time tag
        self._intervals: deque[float] = deque(maxlen=5)
        self._seen_s: float | None = None
        self._limit_s = settings.outage_limit_s
        # the epoch whose time tag jumped, awaiting confirmation: (time_s, east/north m)
        self._pending_time: tuple[float, tuple[float, float] | None] | None = None
        # the last RTK fix passed through, until the next epoch: it confirms a restart
        self._rtk_fix: Epoch | None = None

    @property
    def bank(self) -> KalmanBank | Tracker:
        """The live filter (a self-calibrating filter replaces its bank at each model swap)."""
        return self.engine.bank if isinstance(self.engine, AdaptiveFilter) else self.engine

    @property
    def state_design(self) -> BankDesign | TrackerDesign:
        """The layout of the state that serves (the tracker's, else the bank's): what a saved
        state must match."""
        return self.tracker_design if self.tracker_design is not None else self.design

    @property
    def learned(self) -> LearnedModel | None:
        """What self-calibration has learned (None when the error model is configured)."""
        return self.engine.learned if isinstance(self.engine, AdaptiveFilter) else None

    # -- saved state -----------------------------------------------------------
    def snapshot(self) -> dict[str, object] | None:
        """The filter's state as plain JSON-able data (None before the first filtered fix)."""
        if self.frame is None or self.last_time_s is None or not self.bank.started:
            return None
        return {
            "version": STATE_VERSION,
            "design": repr(self.state_design),
            "time_s": self.last_time_s,
            "reference": [self.frame.lat_deg, self.frame.lon_deg, self.frame.alt_m],
            "x": [float(v) for v in self.bank.x],
            "P": [[float(v) for v in row] for row in self.bank.P],
            "adaptive": (
                self.engine.to_state() if isinstance(self.engine, AdaptiveFilter) else None
            ),
        }

    def restore(
        self,
        state: object,
        *,
        max_age_s: float,
        max_distance_m: float,
        origin: str = "saved filter state",
    ) -> bool:
        """Arm a saved state: it is applied at the first fix if it is younger than
        ``max_age_s`` then and that fix lies within ``max_distance_m`` of its estimate.
        Returns False (and arms nothing) for a state that fails
        :func:`~.saved_state.check_state` (another version or model, a malformed, non-finite
        or not positive-definite one); every reason a state is not used is logged, naming
        ``origin``."""
        checked = check_state(
            state,
            version=STATE_VERSION,
            design=repr(self.state_design),
            n_states=self.state_design.n_states,
        )
        if isinstance(checked, str):
            log.warning("%s not used: %s", origin, checked)
            return False
        if self.adaptive_config is not None and checked.adaptive is not None:
            try:  # the learned models come back at once; the Kalman state at the first fix
                self.engine = AdaptiveFilter.from_state(
                    self.design, checked.adaptive, self.adaptive_config, **self._bank_options
                )
            except (ModelError, ValueError, TypeError, KeyError, ArithmeticError) as exc:
                log.warning("%s: self-calibration state not used: %s", origin, exc)
        self._restore = (checked, max_age_s, max_distance_m, origin)
        return True

    def _apply_restore(self, epoch: Epoch, height: float) -> None:
        assert self._restore is not None
        state, max_age_s, max_distance_m, origin = self._restore
        self._restore = None
        assert epoch.time_s is not None and epoch.lat_deg is not None
        assert epoch.lon_deg is not None
        age = epoch.time_s - state.time_s
        if not 0.0 < age <= max_age_s:
            log.info("%s not used: its age at the first fix is %.0f s (limit %g s)",
                     origin, age, max_age_s)  # fmt: skip
            return
        x, P = state.mean, state.covariance
        frame = LocalFrame(*state.reference)
        e, n, _ = frame.enu_of(epoch.lat_deg, epoch.lon_deg, height)
        i = self.state_design.position_index
        distance_m = math.hypot(float(e) - x[i[0]], float(n) - x[i[1]])
        if distance_m > max_distance_m:
            log.info("%s not used: the first fix is %.0f m from it (limit %g m)",
                     origin, distance_m, max_distance_m)  # fmt: skip
            return
        phi, q = self.state_design.transition(age)
        self.frame = frame
        self.bank.start_from(phi @ x, phi @ P @ phi.T + q)  # the gap is predicted here
        self.last_time_s = None
        self.counters.restored = True
        log.info("%s applied (%.0f s old, %.1f m from the first fix)", origin, age, distance_m)

    # -- the step ------------------------------------------------------------
    def process(self, epoch: Epoch) -> SmoothedFix:
        """Filter one epoch (any mode); never raises on receiver data."""
        c = self.counters
        c.epochs += 1
        if epoch.time_s is None:
            return self._raw(epoch)
        limit_s = self._gap_limit_s(epoch.time_s)
        if self.last_time_s is not None and epoch.time_s <= self.last_time_s:
            if self.last_time_s - epoch.time_s <= limit_s:
                c.out_of_order += 1
                return self._raw(epoch)
            if self.tracker_design is not None and not self._time_confirmed(epoch):
                c.time_rejects += 1
                return self._held(epoch)
            c.clock_resets += 1
            self._restart(epoch)
            self.last_time_s = None
        elif (
            self.tracker_design is not None
            and self.last_time_s is not None
            and epoch.time_s - self.last_time_s > limit_s
            and self.bank.started
            and not self._time_confirmed(epoch)
        ):
            c.time_rejects += 1  # a jump ahead: held until the next epoch continues from it
            return self._held(epoch)
        else:
            self._pending_time = None
        height = epoch.height_m
        if not epoch.has_position:
            if self.last_time_s is not None and self.bank.started:
                self._step(epoch.time_s, np.full(6, math.nan), None)
            return self._raw(epoch)
        assert epoch.lat_deg is not None and epoch.lon_deg is not None
        quality = quality_class(epoch.status)
        changed = self._quality is not None and quality != self._quality
        if changed and self.settings.reset_on_quality_change:
            self.engine.reset_error_state()
            if isinstance(self.engine, AdaptiveFilter):
                self.engine.restart_learning()
            c.quality_resets += 1
        self._quality = quality
        new_solution = self._mode is FixMode.FIX_2D and epoch.mode is FixMode.FIX_3D
        if new_solution and isinstance(self.engine, Tracker):  # confirmed afresh
            self.engine.await_confirmation()
        self._mode = epoch.mode
        if quality == "rtk" and self.settings.rtk_passthrough:
            c.passed_through += 1
            self._restart(epoch)  # resume from here when RTK is lost
            self._rtk_fix = epoch
            return self._raw(epoch)
        if self._restore is not None:
            self._apply_restore(epoch, height or 0.0)
        if self.frame is None:
            self.frame = LocalFrame(epoch.lat_deg, epoch.lon_deg, height or 0.0)
        e, n, u = self.frame.enu_of(epoch.lat_deg, epoch.lon_deg, height or 0.0)
        ve, vn, vu = epoch.velocity_enu_mps()
        if self._velocity_derived(epoch.time_s, float(e), float(n), ve, vn):
            ve = vn = vu = math.nan
        vertical = epoch.mode >= FixMode.FIX_3D and height is not None
        z = np.array(
            [
                float(e),
                ve,
                float(n),
                vn,
                float(u) if vertical else math.nan,
                vu if vertical else math.nan,
            ]
        )
        sig = epoch.sigmas
        gst = None if sig is None else (sig.lon_m, sig.lat_m, sig.alt_m)
        report = self._step(epoch.time_s, z, gst)
        c.filtered += 1
        if isinstance(self.engine, Tracker):
            c.gated = self.bank.rejected
            x = self.bank.x.tolist()
            if self._maybe_reanchor(x):
                x = self.bank.x.tolist()
            rtk_fix, self._rtk_fix = self._rtk_fix, None
            if isinstance(report, TrackerStep) and report.unconfirmed:
                if rtk_fix is None or not self._agrees_with(rtk_fix, epoch):
                    c.unconfirmed += 1  # no fix confirms the estimate yet: nothing to serve
                    return _withheld(epoch)
                self.engine.confirm()  # the receiver's last RTK fix confirms it
            return self._smoothed(epoch, report, x)
        if not report.accepted:
            c.gated += 1
            self._streak += 1
            limit = self.settings.reject_streak_reset
            if self._streak == limit:
                self.engine.reset_error_state()
                c.streak_resets += 1
            elif self._streak >= 2 * limit:
                # start again from this fix: it becomes the new filter's first epoch
                self._restart(epoch)
                self.last_time_s = None
                c.streak_resets += 1
                c.epochs -= 1
                c.filtered -= 1
                return self.process(epoch)
        else:
            self._streak = 0
        x = self.bank.x.tolist()  # plain floats: numpy's per-element access costs more here
        if self._maybe_reanchor(x):
            x = self.bank.x.tolist()
        return self._smoothed(epoch, report, x)

    def _velocity_derived(self, time_s: float, e_m: float, n_m: float, ve_mps: float,
                          vn_mps: float) -> bool:  # fmt: skip
        """True when the receiver's velocity is its fix's own difference, to be set aside
        (core/velocity_source.py); logs each change of that verdict."""
        test = self.velocity_test
        if test is None:
            return False
        before = test.derived
        derived = test.update(time_s, e_m, n_m, ve_mps, vn_mps)
        if derived != before:
            r_end, r_mid = test.shares or (math.nan, math.nan)
            log.info(
                "the receiver's velocity %s its own fixes' differences (share of the "
                "standing displacement it explains %.2f, against %.2f for a Doppler "
                "velocity's interval mean): %s",
                "follows" if derived else "no longer follows",
                r_end,
                r_mid,
                "set aside, filtering on the fixes alone" if derived else "used again",
            )
        return derived

    def _gap_limit_s(self, time_s: float) -> float:
        """The longest interval (s) that is no outage at this epoch: ``outage_limit_s``, or
        twice the receiver's own interval (the median of its last five) where that is longer:
        a 30 s RINEX session (its epochs 30.00003 s apart) has no outage at every epoch. Also
        the engine's restart limit."""
        if self._seen_s is not None and time_s > self._seen_s:
            self._intervals.append(time_s - self._seen_s)
        self._seen_s = time_s
        limit = self.settings.outage_limit_s
        if self._intervals:
            limit = max(limit, 2.0 * statistics.median(self._intervals))
        self._limit_s = limit
        self.bank.outage_limit_s = limit
        return limit

    def _time_confirmed(self, epoch: Epoch) -> bool:
        """True when ``epoch``, whose time tag jumped (an outage, a clock step, a bad date),
        is confirmed by the one before it: that epoch jumped to a time within
        ``outage_limit_s`` before this one (two epochs agree on the new time base) and, when
        both have positions, lies within ``confirm_m`` (or 3 x the receiver's stated
        horizontal sigma, when it states a larger one: :func:`_confirm_allowance_m`) plus
        the distance the Doppler speed covers in between (two fixes agree on the new
        position: the filter restarts from a confirmed fix, never from the first one it
        sees). Otherwise ``epoch`` becomes the pending candidate (and is held)."""
        assert epoch.time_s is not None
        pending, self._pending_time = self._pending_time, None
        here = self._horizontal_m(epoch)
        if pending is not None and 0.0 < epoch.time_s - pending[0] <= self._limit_s:
            there = pending[1]
            if here is None or there is None:
                return True
            assert self.tracker_design is not None
            dt = epoch.time_s - pending[0]
            allowed = _confirm_allowance_m(self.tracker_design.robust.confirm_m, epoch)
            allowed += (epoch.speed_mps or 0.0) * dt
            if math.hypot(here[0] - there[0], here[1] - there[1]) <= allowed:
                return True
        self._pending_time = (epoch.time_s, here)
        return False

    def _horizontal_m(self, epoch: Epoch) -> tuple[float, float] | None:
        """The epoch's east/north in the current frame (m), None without a position/frame."""
        if self.frame is None or epoch.lat_deg is None or epoch.lon_deg is None:
            return None
        e, n, _ = self.frame.enu_of(epoch.lat_deg, epoch.lon_deg, epoch.height_m or 0.0)
        return float(e), float(n)

    def _held(self, epoch: Epoch) -> SmoothedFix:
        """An epoch whose time tag is not trusted: the last estimate, unmoved, where it is
        still good over the jump (:meth:`_holds_over`), else no fix (module docstring)."""
        if self.frame is None or not self.bank.started:
            return self._raw(epoch)
        report = self.bank.last_step if isinstance(self.bank, Tracker) else None
        if report is None or epoch.time_s is None or self.last_time_s is None:
            return self._raw(epoch)
        if not self._holds_over(abs(epoch.time_s - self.last_time_s)):
            return _withheld(epoch)
        return self._smoothed(epoch, report, self.bank.x.tolist())

    def _holds_over(self, gap_s: float) -> bool:
        """True when the estimate, predicted over ``gap_s`` (capped at a day), keeps a
        horizontal position variance within the modelled error's own: a fix's worth."""
        design, error_var = self.tracker_design, self._error_var_m2
        if design is None or error_var is None:
            return False
        phi, q = design.transition(min(gap_s, 86_400.0))
        i = design.position_index[:2]
        P = self.bank.P
        predicted = (phi[i] @ P @ phi[i].T + q[np.ix_(i, i)]).diagonal()
        return bool(predicted.sum() <= error_var[0] + error_var[1])

    def _step(
        self, time_s: float, z: FloatArray, gst: tuple[float | None, ...] | None
    ) -> StepReport | TrackerStep:
        dt = 0.0 if self.last_time_s is None else time_s - self.last_time_s
        self.last_time_s = time_s
        r = self.scaler.variances(gst, dt)
        fresh = not self.bank.started
        report: StepReport | TrackerStep
        if self._error_var_m2 is not None and isinstance(self.engine, Tracker):
            stated = stated_position_variances(r, gst, self._error_var_m2)
            excess_m2 = stated[0::2] - r[0::2]
            r = stated
            report = self.engine.step(dt, z, r, excess_m2)
        else:
            report = self.engine.step(dt, z, r)
        if self.on_step is not None:
            c = self.counters
            resets = c.quality_resets + c.streak_resets + c.reanchors
            restart = fresh or report.reinitialised or resets != self._resets_at_step
            self._resets_at_step = resets
            forward = None
            if isinstance(report, TrackerStep) and isinstance(self.bank, Tracker):
                forward = TrackerForward.of(
                    report, self.bank.design.n_per_axis, self.bank.position_var_floor_m2
                )
            if forward is not None and forward.error_reset:
                restart = True
            self.on_step(
                FilterStep(dt, z.copy(), r.copy(), report.accepted, restart, self.frame, forward)
            )
        learned = self.learned
        if learned is not None and learned.swaps != self._swaps_logged:
            self._swaps_logged = learned.swaps
            models = ", ".join(
                f"{axis} beta {m.beta_per_s:.4g}/s sigma_u {m.sigma_u_m:.3g} m"
                for axis, m in zip(("east", "north", "up"), learned.in_use, strict=True)
            )
            log.info("self-calibration: error model now %s", models)
        return report

    def _agrees_with(self, rtk_fix: Epoch, epoch: Epoch) -> bool:
        """True when ``epoch``'s fix lies within ``confirm_m`` (plus what the largest
        acceleration can add over the interval) of ``rtk_fix`` moved on by its velocity: the
        receiver's last RTK fix confirms the restart at the first fix after it."""
        design, here, there = (
            self.tracker_design,
            self._horizontal_m(epoch),
            self._horizontal_m(rtk_fix),
        )
        if design is None or here is None or there is None:
            return False
        if epoch.time_s is None or rtk_fix.time_s is None:
            return False
        dt_s = epoch.time_s - rtk_fix.time_s
        if not 0.0 < dt_s <= self._limit_s:
            return False
        ve, vn, _ = rtk_fix.velocity_enu_mps()
        moved_e = here[0] - there[0] - (0.0 if math.isnan(ve) else ve * dt_s)
        moved_n = here[1] - there[1] - (0.0 if math.isnan(vn) else vn * dt_s)
        slack_m = design.robust.confirm_m + 0.5 * design.motion[0].max_accel_mps2 * dt_s**2
        return math.hypot(moved_e, moved_n) <= slack_m

    def _restart(self, epoch: Epoch) -> None:
        self.engine.reset()
        if self.velocity_test is not None:
            self.velocity_test.interrupt()
        self.frame = None if self.settings.reference is None else self.frame
        self.last_time_s = epoch.time_s
        self._streak = 0

    def _maybe_reanchor(self, x: list[float]) -> bool:
        """Move the frame to the estimate when it is too far from it; ``x`` is the state."""
        if self.frame is None or self.settings.reference is not None:
            return False
        pos0 = self.bank.position_m
        if math.hypot(float(pos0[0]), float(pos0[1])) <= self.settings.reanchor_distance_m:
            return False
        pos = self.bank.position_m
        lat, lon, alt = self.frame.geodetic_of(float(pos[0]), float(pos[1]), float(pos[2]))
        self.frame = LocalFrame(lat, lon, alt)
        self.bank.shift_position(-pos)
        if self.velocity_test is not None:
            self.velocity_test.interrupt()
        self.counters.reanchors += 1
        return True

    # -- outputs ---------------------------------------------------------------
    def _raw(self, epoch: Epoch) -> SmoothedFix:
        return SmoothedFix.unfiltered(epoch)

    def _smoothed(
        self, epoch: Epoch, step: StepReport | TrackerStep, x: list[float]
    ) -> SmoothedFix:
        """The published fix from the state ``x`` (plain floats) and the bank's covariance."""
        assert self.frame is not None
        bank = self.bank
        P = bank.P
        if isinstance(bank, Tracker):
            pos_l = bank.position_m.tolist()
            vel_l = bank.velocity_mps.tolist()
            e3 = bank.error_m.tolist()
            err: tuple[float, float, float] | None = (e3[0], e3[1], e3[2])
            pi = [int(i) for i in bank.design.position_index]
            vi = [bank.design.velocity_index(a) for a in range(3)]
        else:
            n = self.design.n_per_axis
            pi = [0, n, 2 * n]
            vi = [1, n + 1, 2 * n + 1]
            pos_l = [x[0], x[n], x[2 * n]]
            vel_l = [x[1], x[n + 1], x[2 * n + 1]]
            err = (x[2], x[n + 2], x[2 * n + 2]) if self.design.augmented else None
        vel = (vel_l[0], vel_l[1], vel_l[2])
        lat, lon, alt_hae = self.frame.geodetic_of(pos_l[0], pos_l[1], pos_l[2])
        # a 3-D fix without a height (an empty GGA altitude) has fed no vertical row: its
        # served height stays empty like the receiver's, not the frame's unmeasured origin
        vertical = epoch.mode >= FixMode.FIX_3D and epoch.height_m is not None
        geoid = epoch.geoid_sep_m
        alt_hae_m, alt_msl_m = epoch.alt_hae_m, epoch.alt_msl_m
        if vertical:
            if alt_hae_m is not None or geoid is not None:
                alt_hae_m = alt_hae
                alt_msl_m = None if geoid is None else alt_hae - geoid
            else:  # the receiver gave MSL only: the filter ran on MSL heights
                alt_msl_m = alt_hae
        # the receiver's epoch with the filter's position and velocity, its fields in Epoch's
        # order (dataclasses.replace costs twice as much, keywords a third more)
        smoothed = Epoch(
            epoch.device,
            epoch.time_s,
            epoch.mode,
            epoch.status,
            lat,
            lon,
            alt_hae_m,
            alt_msl_m,
            geoid,
            math.hypot(vel[0], vel[1]),
            track_deg(vel[0], vel[1]),
            vel[2] if vertical else None,
            vel if vertical else (vel[0], vel[1], 0.0),
            epoch.satellites_used,
            epoch.dops,
            epoch.sigmas,
            epoch.discards,
            epoch.protocol,
            epoch.magvar_deg,
            None,  # position_cov_enu_m2: the computed fix's, not the smoothed one's
        )
        if isinstance(bank, Tracker):
            var_e, var_n, var_u = bank.reported_position_var_m2.tolist()
        else:
            var_e, var_n, var_u = P.item(pi[0], pi[0]), P.item(pi[1], pi[1]), P.item(pi[2], pi[2])
        unc = FixUncertainty(
            sigma_e_m=math.sqrt(var_e),
            sigma_n_m=math.sqrt(var_n),
            sigma_u_m=math.sqrt(var_u) if vertical else None,
            cov_en_m2=P.item(pi[0], pi[1]),
            sigma_vel_enu_mps=_velocity_sigmas(P, vi, vertical),
            cov_vel_en_m2ps2=(
                P.item(vi[0], vi[1]) if vi[0] is not None and vi[1] is not None else 0.0
            ),
        )
        innov = step.innovation.tolist()
        c = self.counters
        robust = isinstance(bank, Tracker)
        report = FilterReport(
            error_enu_m=err,
            sigma_enu_m=(unc.sigma_e_m, unc.sigma_n_m, math.sqrt(var_u)),
            innovation_enu_m=(innov[0], innov[2], innov[4]),
            nis=step.nis,
            gated=not step.accepted,
            gated_epochs=bank.rejected,
            epochs=bank.epochs,
            downweighted_rows=c.downweighted if robust else None,
            rejected_rows=c.rejected_rows if robust else None,
            error_resets=c.error_resets if robust else None,
            reinits=c.reinits if robust else None,
            time_rejects=c.time_rejects if robust else None,
            unconfirmed=c.unconfirmed if robust else None,
            still_epochs=c.still_epochs if robust else None,
            velocity_set_aside=c.velocity_set_aside if robust else None,
        )
        return SmoothedFix(smoothed, epoch, True, unc, report)


def _withheld(epoch: Epoch) -> SmoothedFix:
    """``epoch`` served without a position (a time tag or an estimate not yet confirmed);
    the receiver's fix is kept as the raw one."""
    return SmoothedFix(_without_fix(epoch), epoch, False, None, None)


def _without_fix(epoch: Epoch) -> Epoch:
    """``epoch`` as a time tag without a fix: no position, velocity or height."""
    return Epoch(epoch.device, epoch.time_s, FixMode.NO_FIX, epoch.status,
                 protocol=epoch.protocol)  # fmt: skip


def _confirm_allowance_m(confirm_m: float, epoch: Epoch) -> float:
    """How far apart (m, horizontally) two fixes of a stationary antenna may lie and still
    confirm each other: ``confirm_m``, or, when the receiver states its sigmas, 3 x the
    horizontal sigma of their difference, sqrt(2) x hypot(sigma_e, sigma_n) (two
    independent fixes of this epoch's quality; 3 sigma of a Rayleigh-like distance is its
    99 % point), whichever is larger."""
    sig = epoch.sigmas
    if sig is None or sig.lat_m is None or sig.lon_m is None:
        return confirm_m
    stated = math.sqrt(2.0) * math.hypot(sig.lat_m, sig.lon_m)
    return max(confirm_m, 3.0 * stated) if math.isfinite(stated) else confirm_m


def _velocity_sigmas(
    P: FloatArray, rows: list[int | None], vertical: bool
) -> tuple[float, float, float | None] | None:
    """1-sigma of the east, north and up velocity states (m/s) at ``rows`` of ``P``; None
    when the horizontal velocity is not a state (a static antenna)."""
    if rows[0] is None or rows[1] is None:
        return None
    up = rows[2]
    return (
        math.sqrt(P.item(rows[0], rows[0])),
        math.sqrt(P.item(rows[1], rows[1])),
        math.sqrt(P.item(up, up)) if vertical and up is not None else None,
    )
