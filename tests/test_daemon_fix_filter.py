"""The daemon's filter policies on epochs: sim receiver end to end, 2-D fixes, RTK, resets."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from markovgps.core.frames import LocalFrame
from markovgps.core.measurement import GstScaler
from markovgps.daemon.config import DEFAULTS, MotionConfig, MotionModel
from markovgps.daemon.service.gpsd_json import markovgps_object
from markovgps.daemon.tracking.build import filter_from_config
from markovgps.daemon.tracking.fix_filter import FilterSettings, FixFilter
from markovgps.drivers.decoder import StreamDecoder
from markovgps.drivers.epoch import Epoch, FixMode, FixStatus
from markovgps.drivers.sources.sim import (
    SIM_SITE,
    SIM_WHITE_SIGMA_M,
    SIM_WHITE_SIGMA_MPS,
    SimSource,
    sim_design,
)
from markovgps.drivers.sources.uri import SimSettings


def _filter(motion: str = "static", **settings: object) -> FixFilter:
    scaler = GstScaler(SIM_WHITE_SIGMA_M, SIM_WHITE_SIGMA_MPS)
    return FixFilter(sim_design(motion), scaler, FilterSettings(**settings))  # type: ignore[arg-type]


def _sim_epochs(n: int, seed: int, motion: str = "static"):  # type: ignore[no-untyped-def]
    src = SimSource(SimSettings(seed=seed, motion=motion, speed=math.inf))
    src.open()
    dec = StreamDecoder(src.path)
    for _ in range(n):
        chunk = src.read(1.0)
        assert chunk is not None
        for rep in dec.feed(chunk.data, chunk.rx_time_s):
            if isinstance(rep, Epoch):
                yield rep, src.truth(rep.time_s or 0.0)


def test_sim_receiver_through_decoder_and_filter_is_consistent() -> None:
    """The filter with the sim's true model: smoothed error well below raw, NEES ~ 1."""
    ff = _filter("static", gate_probability=None)
    frame = LocalFrame(*SIM_SITE)
    raw_sq, sm_sq, nees = [], [], []
    for k, (epoch, truth) in enumerate(_sim_epochs(5400, seed=4)):
        out = ff.process(epoch)
        assert out.filtered and out.uncertainty is not None and truth is not None
        if k < 1800:
            continue
        te, tn, _ = frame.to_enu(*truth)
        re, rn, _ = frame.to_enu(epoch.lat_deg, epoch.lon_deg, 0.0)
        se, sn, _ = frame.to_enu(out.epoch.lat_deg, out.epoch.lon_deg, 0.0)
        raw_sq.append((float(re) - float(te)) ** 2 + (float(rn) - float(tn)) ** 2)
        sm_sq.append((float(se) - float(te)) ** 2 + (float(sn) - float(tn)) ** 2)
        unc = out.uncertainty
        nees.append(
            (float(se) - float(te)) ** 2 / unc.sigma_e_m**2
            + (float(sn) - float(tn)) ** 2 / unc.sigma_n_m**2
        )
    assert math.sqrt(np.mean(sm_sq)) < 0.6 * math.sqrt(np.mean(raw_sq))
    assert 0.6 < float(np.mean(nees)) < 6.0  # 2 dof; one 1 h run: the error is a slow bias


def _epoch(t: float, **kw: object) -> Epoch:
    base = {
        "device": "test",
        "time_s": t,
        "mode": FixMode.FIX_3D,
        "status": FixStatus.AUTONOMOUS,
        "lat_deg": 48.0,
        "lon_deg": 11.0,
        "alt_hae_m": 500.0,
        "speed_mps": 0.0,
        "track_deg": 0.0,
    }
    base.update(kw)
    return Epoch(**base)  # type: ignore[arg-type]


def test_a_zero_speed_without_a_track_measures_the_horizontal_velocity() -> None:
    """RMC of a standing receiver: speed 0.0, track empty. Both horizontal components are
    then 0 (to the speed's resolution); a speed above it without a track gives no row."""
    assert _epoch(0.0, track_deg=None).velocity_enu_mps()[:2] == (0.0, 0.0)
    e, n, _ = _epoch(0.0, speed_mps=2.0, track_deg=None).velocity_enu_mps()
    assert math.isnan(e) and math.isnan(n)


def test_2d_fix_does_not_feed_the_held_altitude() -> None:
    ff = _filter()
    for k in range(100):
        ff.process(_epoch(1000.0 + k))
    var_up = float(ff.bank.P[2 * 4, 2 * 4])
    out = ff.process(_epoch(1100.0, mode=FixMode.FIX_2D, alt_hae_m=900.0))  # a stale altitude
    assert out.filtered
    assert float(ff.bank.P[8, 8]) >= var_up  # no vertical update
    assert abs(float(ff.bank.x[8])) < 1.0  # the 400 m jump was not taken
    assert out.uncertainty is not None and out.uncertainty.sigma_u_m is None


def test_a_3d_fix_without_a_height_is_served_without_one() -> None:
    """An empty GGA altitude in a 3-D fix (the f9k drive has one): no vertical row, and the
    served height is empty like the receiver's, never the frame origin's 0 m."""
    ff = _filter()
    for k in range(10):
        ff.process(_epoch(1000.0 + k))
    out = ff.process(_epoch(1010.0, alt_hae_m=None))
    assert out.filtered and out.epoch.height_m is None
    assert out.uncertainty is not None and out.uncertainty.sigma_u_m is None
    first = _filter().process(_epoch(0.0, alt_hae_m=None))  # nor as the very first fix
    assert first.epoch.height_m is None


def test_rtk_passes_through_and_quality_change_resets_error_state() -> None:
    ff = _filter()
    for k in range(50):
        ff.process(_epoch(1000.0 + k))
    out = ff.process(_epoch(1050.0, status=FixStatus.RTK_FIXED, lat_deg=48.00001))
    assert not out.filtered and out.epoch.lat_deg == 48.00001
    assert ff.counters.passed_through == 1 and ff.counters.quality_resets == 1
    out = ff.process(_epoch(1051.0, status=FixStatus.DGPS))
    assert out.filtered and ff.counters.quality_resets == 2


def test_out_of_order_and_timeless_epochs_pass_raw() -> None:
    ff = _filter()
    ff.process(_epoch(1000.0))
    assert not ff.process(_epoch(999.0)).filtered
    assert not ff.process(_epoch(1000.0)).filtered
    assert not ff.process(dataclasses.replace(_epoch(0.0), time_s=None)).filtered
    assert ff.counters.out_of_order == 2


def test_a_clock_that_steps_back_beyond_the_outage_limit_restarts_the_filter() -> None:
    # a receiver whose clock was reset, or a replay starting its next pass: every later
    # epoch is "older" than the last one; it must not pass raw forever
    ff = _filter(outage_limit_s=30.0)
    for k in range(100):
        ff.process(_epoch(1000.0 + k))
    assert not ff.process(_epoch(1099.0 - 30.0)).filtered  # within the limit: stale, raw
    again = [ff.process(_epoch(500.0 + k)) for k in range(20)]
    assert all(out.filtered for out in again)
    assert ff.counters.clock_resets == 1 and ff.counters.out_of_order == 1


def test_gate_streak_recovers_instead_of_locking_out() -> None:
    ff = _filter(gate_probability=0.9999, reject_streak_reset=5)
    for k in range(300):
        ff.process(_epoch(1000.0 + k))
    # the receiver jumps 200 m north and stays there (a new site, or a new error mode)
    jumped = [ff.process(_epoch(1300.0 + k, lat_deg=48.0018)) for k in range(40)]
    assert ff.counters.gated >= 5 and ff.counters.streak_resets >= 1
    last = jumped[-1].epoch
    assert last.lat_deg is not None and abs(last.lat_deg - 48.0018) < 2e-5  # followed within 2 m


def test_state_snapshot_restores_at_an_agreeing_first_fix() -> None:
    ff = _filter()
    for k in range(600):
        ff.process(_epoch(1000.0 + k))
    state = ff.snapshot()
    assert state is not None
    fresh = _filter()
    assert fresh.restore(state, max_age_s=3600.0, max_distance_m=50.0)
    out = fresh.process(_epoch(1700.0))
    assert fresh.counters.restored and out.uncertainty is not None
    # far better than a cold start's first epoch (whose sigma is the raw error's)
    assert out.uncertainty.sigma_e_m < 0.8 * math.hypot(1.5, 0.4)
    other = _filter()
    assert other.restore(state, max_age_s=3600.0, max_distance_m=50.0)
    other.process(_epoch(1700.0, lat_deg=48.01))  # 1 km away: not restored
    assert not other.counters.restored
    stale = _filter()
    stale.restore(state, max_age_s=60.0, max_distance_m=50.0)
    stale.process(_epoch(1700.0))
    assert not stale.counters.restored


def test_self_calibration_learns_from_a_wrong_prior_and_persists() -> None:
    from markovgps.core.adaptive import AdaptiveConfig
    from markovgps.core.design import AxisDesign, BankDesign
    from markovgps.core.models import ErrorModel

    truth = sim_design("static")
    wrong = BankDesign(
        tuple(AxisDesign(a.vehicle, ErrorModel(0.05, 10.0)) for a in truth.axes), truth.velocity
    )
    scaler = GstScaler(SIM_WHITE_SIGMA_M, SIM_WHITE_SIGMA_MPS)
    ff = FixFilter(wrong, scaler, FilterSettings(), AdaptiveConfig())
    for epoch, _ in _sim_epochs(3600, seed=12):
        ff.process(epoch)
    learned = ff.learned
    assert learned is not None and learned.fits > 0 and learned.swaps > 0
    for model, axis in zip(learned.in_use, truth.axes, strict=True):
        assert axis.error is not None
        assert abs(math.log(model.sigma_u_m / axis.error.sigma_u_m)) < math.log(1.6)
    state = ff.snapshot()
    assert state is not None and state["adaptive"] is not None
    again = FixFilter(wrong, scaler, FilterSettings(), AdaptiveConfig())
    assert again.restore(state, max_age_s=3600.0, max_distance_m=50.0)
    assert again.learned is not None and again.learned.in_use == learned.in_use


def test_a_bad_time_tag_or_an_absurd_fix_never_moves_the_served_fix() -> None:
    """The default (robust) filter on a standing receiver; planted: an RMC year "99" (the
    time 27 years back, and 73 ahead), a clock step back beyond outage_limit_s, a fix 4000
    km off, and after a real 60 s outage a second fix 4000 km off. The served position never
    moves by more than the fixes' own noise would move it, the planted epochs are counted,
    and the filter restarts after the outage from the fixes that confirm each other. An epoch
    whose time tag jumped is served without a position: over such a jump a vehicle could be
    anywhere (the static model's case is the next test)."""
    ff = filter_from_config(DEFAULTS)
    limit = ff.settings.outage_limit_s
    rng = np.random.default_rng(11)
    year_s = 365.25 * 86400.0
    t0 = 1.7e9
    planted = {
        60: {"time_s": t0 + 60 - 27 * year_s},
        62: {"time_s": t0 + 62 + 73 * year_s},
        64: {"time_s": t0 + 64 - 3 * limit},
        66: {"lat_deg": 10.0},
        131: {"lat_deg": 10.0},  # the second fix after the outage (70-129 missing)
    }
    # after the outage, 130 and 131 (4000 km off) do not confirm each other, nor 131 and 132:
    # the filter restarts at 133 from 132, the fix it confirms
    jumped = (60, 62, 64, 130, 131, 132)
    served = []
    for k in [*range(70), *range(130, 160)]:
        fields = {
            "lat_deg": 48.0 + float(rng.normal(0.0, 1.0)) / 111e3,
            "lon_deg": 11.0 + float(rng.normal(0.0, 1.0)) / 74e3,
        } | planted.get(k, {})
        out = ff.process(_epoch(fields.pop("time_s", t0 + k), **fields))
        served.append((k, out))
        if k == 50:  # a start whose first fix the next did not confirm may restart once
            reinits_before = ff.counters.reinits
    frame = LocalFrame(48.0, 11.0, 500.0)
    for k, out in served:
        if k in jumped or not out.filtered:  # held, or a start's fix not yet confirmed
            assert out.epoch.mode is FixMode.NO_FIX and not out.epoch.has_position, k
            assert out.raw.has_position and not out.filtered, k  # the receiver's, kept
            continue
        e, n, _ = frame.to_enu(out.epoch.lat_deg, out.epoch.lon_deg, 500.0)
        assert math.hypot(float(e), float(n)) < 5.0, k  # 4000 km never served
    c = ff.counters
    assert c.time_rejects >= 3 and c.clock_resets == 0 and c.reinits == reinits_before
    before = {k: out for k, out in served}
    a, b = before[65].epoch, before[66].epoch  # rejected: the estimate of the epoch before
    moved = (
        frame.to_enu(b.lat_deg, b.lon_deg, 500.0)[0] - frame.to_enu(a.lat_deg, a.lon_deg, 500.0)[0]
    )
    assert abs(float(moved)) < 0.5
    assert before[159].filtered  # restarted after the outage, from confirmed fixes
    report = before[159].report
    assert report is not None
    obj = markovgps_object(report, raw=before[159].raw)
    assert obj["nTimeRej"] == c.time_rejects and obj["nReject"] == c.rejected_rows >= 1
    # withheld: the start (0; and 1 when the second fix restarted it) and the restart after
    # the outage (133), each until the next fix confirms it
    withheld = {k for k, out in served if not out.filtered and k not in jumped}
    assert {0, 133} <= withheld <= {0, 1, 133}
    assert obj["nUnconf"] == c.unconfirmed == len(withheld)


def test_a_static_antenna_keeps_its_estimate_over_a_time_jump() -> None:
    """With ``model = "static"`` the position cannot have moved over any jump of the time
    tag: the held epoch is served as the last estimate, unmoved."""
    cfg = dataclasses.replace(DEFAULTS, motion=MotionConfig(model=MotionModel.STATIC,
                              alpha_per_s=1.0, sigma_x_mps=0.0))  # fmt: skip
    ff = filter_from_config(cfg)
    t0 = 1.7e9
    for k in range(30):
        last = ff.process(_epoch(t0 + k, lat_deg=48.0 + 1e-6 * (k % 3)))
    held = ff.process(_epoch(t0 + 29 - 27 * 365.25 * 86400.0, lat_deg=48.01))
    assert ff.counters.time_rejects == 1
    assert held.epoch.has_position and held.epoch.mode is FixMode.FIX_3D
    assert held.epoch.lat_deg == last.epoch.lat_deg and held.epoch.lon_deg == last.epoch.lon_deg


def test_a_receiver_at_30_s_has_no_outage_at_every_epoch() -> None:
    """A RINEX session at its 30 s interval (GEONET's epochs are 30.00003 s apart once the
    receiver clock is solved): the outage limit is twice the receiver's own interval, so no
    epoch is held for its time tag and each is filtered; a real gap of four intervals is
    still an outage."""
    ff = filter_from_config(DEFAULTS)
    assert ff.settings.outage_limit_s == 30.0
    t = 1.7e9
    outs = []
    for k in range(20):
        t += 30.00003 if k != 10 else 120.0
        outs.append(ff.process(_epoch(t, lat_deg=48.0 + 1e-6 * (k % 3))))
    assert ff.counters.time_rejects == 1  # the 120 s gap, held until the next epoch
    # the start, and the restart after the gap, each await the next fix's confirmation
    assert ff.counters.unconfirmed == 2
    assert sum(o.filtered for o in outs) == 17


def test_a_bad_first_fix_is_never_served() -> None:
    """A cold start whose first fix is 70 m off, on a standing receiver, then a 20 s outage
    whose first fix after it is 70 m off too. Neither is served: the start's fix awaits
    the next one, which restarts the filter from itself (both withheld, ``unconfirmed``),
    and the fix after the gap, which moved the estimate by more than break_sigma of the
    receiver's error, awaits the next one in the same way."""
    ff = filter_from_config(DEFAULTS)
    rng = np.random.default_rng(12)
    frame = LocalFrame(48.0, 11.0, 500.0)
    for k in [*range(40), *range(60, 80)]:
        offset_m = 70.0 if k in (0, 60) else 0.0
        out = ff.process(
            _epoch(
                1.7e9 + k,
                lat_deg=48.0 + (offset_m + float(rng.normal(0.0, 1.0))) / 111e3,
                lon_deg=11.0 + float(rng.normal(0.0, 1.0)) / 74e3,
            )
        )
        if out.epoch.has_position:
            e, n, _ = frame.to_enu(out.epoch.lat_deg, out.epoch.lon_deg, 500.0)
            assert math.hypot(float(e), float(n)) < 10.0, k
        else:
            assert k in (0, 1, 60, 61), k
    assert ff.counters.unconfirmed >= 2


def test_the_last_rtk_fix_confirms_the_first_fix_after_it() -> None:
    """RTK fixes pass through; when RTK is lost the tracker starts again from the first
    DGPS fix. That fix is served at once where it agrees with the last RTK fix moved on by
    its velocity (a receiver that loses RTK for a moment gives no mode-1 epoch), and
    withheld until the next fix where it does not (50 m off)."""
    ff = filter_from_config(DEFAULTS)
    t0 = 1.7e9
    rtk, dgps = FixStatus.RTK_FIXED, FixStatus.DGPS
    served = {}
    for k in range(40):
        north_m = 10.0 * k  # driving north at 10 m/s
        status = rtk if k < 10 or 20 <= k < 30 else dgps
        if k in (10, 11):
            north_m += 0.5  # DGPS half a metre from RTK
        elif k in (30, 31):
            north_m += 50.0 if k == 30 else 0.5
        out = ff.process(
            _epoch(t0 + k, status=status, lat_deg=48.0 + north_m / 111e3, speed_mps=10.0)
        )
        served[k] = out.epoch.has_position
    assert served[10] and served[11]  # confirmed by the RTK fix before it
    assert not served[30] and served[32]  # 50 m off: awaits the next fix
    assert ff.counters.unconfirmed >= 1 and ff.counters.passed_through == 20


def test_the_first_3d_fixes_after_2d_ones_are_a_new_solution() -> None:
    """A cold start's 2-D fixes (a held altitude) sit 80 m from the first 3-D ones: the
    estimate awaits confirmation as at a start, so the first 3-D fix starts it again
    there, instead of three epochs of rejections until a model break; that fix is served
    once the next one confirms it."""
    ff = filter_from_config(DEFAULTS)
    t0 = 1.7e9
    for k in range(5):
        ff.process(_epoch(t0 + k, mode=FixMode.FIX_2D, alt_hae_m=None))
    frame = LocalFrame(48.0, 11.0, 500.0)
    for k in range(5, 8):
        out = ff.process(_epoch(t0 + k, lat_deg=48.0 + 80.0 / 111e3))
        if k == 5:
            assert not out.epoch.has_position  # the new start, unconfirmed
            continue
        _, n, _ = frame.to_enu(out.epoch.lat_deg, out.epoch.lon_deg, 500.0)
        assert abs(float(n) - 80.0) < 2.0, k
