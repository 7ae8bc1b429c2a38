"""The robust tracker (core/tracker.py): real vehicle motion is never rejected, one absurd
fix never moves the estimate, a static antenna smooths without a singular matrix."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from markovgps.core.models import ErrorModel
from markovgps.core.smoother import rts
from markovgps.core.tracker import (
    ErrorComponents,
    Motion,
    MotionKind,
    Tracker,
    TrackerDesign,
    TrackerForward,
)

SIGMA_P_M, SIGMA_V_MPS = 0.5, 0.05
R = np.array([SIGMA_P_M**2, SIGMA_V_MPS**2] * 3)


def _design(kind: MotionKind) -> TrackerDesign:
    m = Motion(kind)
    e = ErrorComponents(slow=ErrorModel(0.001, 1.0), fast_sigma_m=0.3, fast_tau_s=60.0)
    return TrackerDesign((m, m, m), (e, e, e))


def _z(pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
    z = np.empty(6)
    z[0::2], z[1::2] = pos, vel
    return z


def _braking_drive() -> tuple[np.ndarray, np.ndarray]:
    """True east position and velocity at 1 Hz: cruise at 20 m/s, brake at 8 m/s^2 to a
    stop, stand 30 s, accelerate at 4 m/s^2 (piecewise-constant acceleration, exact)."""
    acc = np.array([0.0] * 20 + [-8.0, -8.0, -4.0] + [0.0] * 30 + [4.0] * 5 + [0.0] * 20)
    v = np.concatenate([[20.0], 20.0 + np.cumsum(acc)])
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[:-1] + v[1:]))])
    return x, v


def test_braking_at_8_mps2_and_accelerating_are_not_rejected() -> None:
    rng = np.random.default_rng(1)
    x, v = _braking_drive()
    tr = Tracker(_design(MotionKind.KINEMATIC))
    for k in range(len(x)):
        pos = np.array([x[k], 0.0, 0.0]) + rng.normal(0.0, SIGMA_P_M, 3)
        vel = np.array([v[k], 0.0, 0.0]) + rng.normal(0.0, SIGMA_V_MPS, 3)
        step = tr.step(1.0, _z(pos, vel), R)
        assert step.weight[1] == 1.0, k  # the Doppler velocity always at full weight
        assert step.weight[0] > 0.0, k  # the position never rejected
        assert abs(tr.position_m[0] - x[k]) < 5.0 * SIGMA_P_M + 1.5, k
    assert tr.counters.rejected_position == tr.counters.rejected_velocity == 0


def test_one_absurd_fix_or_doppler_does_not_move_the_estimate() -> None:
    rng = np.random.default_rng(2)
    tr = Tracker(_design(MotionKind.KINEMATIC))
    for k in range(60):
        pos = rng.normal(0.0, SIGMA_P_M, 3)
        vel = rng.normal(0.0, SIGMA_V_MPS, 3)
        if k == 40:
            pos = pos + np.array([5.0e6, -3.0e6, 1.0e4])  # thousands of km off
        if k == 45:
            vel = vel + np.array([170.0, 0.0, 0.0])  # a bad Doppler solution
        before = tr.position_m.copy()
        tr.step(1.0, _z(pos, vel), R)
        if k in (40, 45):
            assert np.all(np.abs(tr.position_m - before) < 0.5), k
    # the bad Doppler solution discards the epoch's three velocity rows (one solution)
    assert tr.counters.rejected_position == 3 and tr.counters.rejected_velocity == 3
    assert tr.counters.reinits == 0


def test_a_doppler_outlier_the_positions_contradict_is_rejected() -> None:
    """Standing still, a Doppler velocity of 5 m/s is within what a car can do in a second
    (8 m/s^2), but the next fix shows no displacement: the velocity row is rejected and the
    estimate stays; a real start, whose fixes move with the Doppler, is taken."""
    rng = np.random.default_rng(5)
    tr = Tracker(_design(MotionKind.KINEMATIC))
    for k in range(40):
        pos = rng.normal(0.0, SIGMA_P_M, 3)
        vel = rng.normal(0.0, SIGMA_V_MPS, 3)
        if k == 30:
            vel = vel + np.array([5.0, 0.0, 0.0])
        before = tr.position_m.copy()
        step = tr.step(1.0, _z(pos, vel), R)
        if k == 30:
            assert step.weight[1] == 0.0
            assert abs(tr.position_m[0] - before[0]) < 0.5
    assert tr.counters.rejected_velocity == 3  # the epoch's Doppler solution, all axes
    x, v = _braking_drive()
    start = Tracker(_design(MotionKind.KINEMATIC))
    for k in range(len(x)):
        pos = np.array([x[k], 0.0, 0.0]) + rng.normal(0.0, SIGMA_P_M, 3)
        vel = np.array([v[k], 0.0, 0.0]) + rng.normal(0.0, SIGMA_V_MPS, 3)
        assert start.step(1.0, _z(pos, vel), R).weight[1] == 1.0, k
    assert start.counters.rejected_velocity == 0


def test_a_wrong_velocity_estimate_restarts_from_agreeing_dopplers() -> None:
    """When the filter's velocity is wrong (here set so), the Doppler velocities look
    impossible; three that agree with one another restart the velocity from them."""
    rng = np.random.default_rng(6)
    design = _design(MotionKind.KINEMATIC)
    tr = Tracker(design)
    speed = np.array([10.0, 0.0, 0.0])  # driving east, so the stillness detector is off

    def step(k: int) -> None:
        pos = speed * k + rng.normal(0.0, SIGMA_P_M, 3)
        tr.step(1.0, _z(pos, speed + rng.normal(0.0, SIGMA_V_MPS, 3)), R)

    for k in range(30):
        step(k)
    vi = design.velocity_index(0)
    assert vi is not None and tr.counters.reinits == 0
    tr.x[vi] = 40.0
    for k in range(30, 30 + design.robust.break_epochs):
        step(k)
    assert tr.counters.reinits == 1
    assert abs(tr.velocity_mps[0] - 10.0) < 5.0 * SIGMA_V_MPS


def test_a_confirmed_jump_restarts_at_once() -> None:
    """The raw fixes move 200 m and stay: after break_epochs the position follows them."""
    rng = np.random.default_rng(3)
    tr = Tracker(_design(MotionKind.KINEMATIC))
    offset = np.zeros(3)
    for k in range(80):
        if k == 50:
            offset = np.array([200.0, 0.0, 0.0])
        pos = offset + rng.normal(0.0, SIGMA_P_M, 3)
        tr.step(1.0, _z(pos, rng.normal(0.0, SIGMA_V_MPS, 3)), R)
        if k == 50 + tr.design.robust.break_epochs + 1:
            assert abs(tr.position_m[0] - 200.0) < 5.0
    assert tr.counters.reinits == 1


def test_static_model_smooths_without_a_singular_matrix() -> None:
    rng = np.random.default_rng(4)
    tr = Tracker(_design(MotionKind.STATIC))
    steps = []
    for _ in range(600):
        z = _z(rng.normal(0.0, 1.0, 3), np.full(3, np.nan))
        steps.append(tr.step(1.0, z, R))
    phi = np.array([s.phi for s in steps])
    xs, Ps = rts(phi, np.array([s.x_pred for s in steps]), np.array([s.P_pred for s in steps]),
                 np.array([s.x for s in steps]), np.array([s.P for s in steps]))  # fmt: skip
    assert np.all(np.isfinite(xs)) and np.all(np.isfinite(Ps))
    i = tr.design.position_index
    # a constant position: smoothed the same everywhere, and no less certain than filtered
    assert np.ptp(xs[:, i[0]]) < 1e-6 + 1e-9 * abs(xs[0, i[0]])
    assert np.all(Ps[:, i[0], i[0]] <= steps[-1].P[i[0], i[0]] * (1 + 1e-6))


def test_standing_still_on_doppler_holds_the_position_like_the_static_model() -> None:
    """A moving-antenna tracker whose Doppler says "still" (within 3 sigma_v at both ends of
    each interval) takes zero-velocity steps: its position covariance is the static model's,
    which a Singer acceleration of max_accel/2 at every epoch would not allow."""
    rng = np.random.default_rng(5)
    moving, static = Tracker(_design(MotionKind.KINEMATIC)), Tracker(_design(MotionKind.STATIC))
    for _ in range(300):
        pos = rng.normal(0.0, 1.0, 3)
        # a Doppler at a third of its configured sigma: never beyond the 3-sigma bound
        moving.step(1.0, _z(pos, rng.normal(0.0, SIGMA_V_MPS / 3.0, 3)), R)
        static.step(1.0, _z(pos, np.full(3, np.nan)), R)
    assert moving.counters.still_epochs == 299
    p_moving = np.diag(moving.position_cov_m2)
    p_static = np.diag(static.position_cov_m2)
    np.testing.assert_allclose(p_moving, p_static, rtol=1e-6)
    np.testing.assert_allclose(moving.position_m, static.position_m, atol=1e-6)


def test_the_forward_pass_kept_per_axis_block_smooths_as_the_full_one() -> None:
    """The state never couples the axes (per-axis transition, rows and resets): the
    covariance stays block-diagonal through manoeuvres, outliers and a model break, and
    RTS per axis block over the compact forward pass equals RTS over the full one."""
    rng = np.random.default_rng(6)
    x, v = _braking_drive()
    tr = Tracker(_design(MotionKind.KINEMATIC))
    steps = []
    for k in range(len(x)):
        pos = np.array([x[k], -0.5 * x[k], 0.0]) + rng.normal(0.0, SIGMA_P_M, 3)
        vel = np.array([v[k], -0.5 * v[k], 0.0]) + rng.normal(0.0, SIGMA_V_MPS, 3)
        if k == 30:
            pos[1] += 80.0  # an outlier on one axis
        if k >= 60:
            pos[0] += 40.0  # a jump that the next epochs confirm
        steps.append(tr.step(1.0, _z(pos, vel), R))
    sizes = tr.design.n_per_axis
    mask = np.zeros((tr.design.n_states,) * 2, dtype=bool)
    for o, n in zip(tr.design.offsets, sizes, strict=True):
        mask[o : o + n, o : o + n] = True
    assert all(np.all(s.P[~mask] == 0.0) and np.all(s.P_pred[~mask] == 0.0) for s in steps)
    full_x, full_P = rts(*(np.array([getattr(s, m) for s in steps])
                           for m in ("phi", "x_pred", "P_pred", "x", "P")))  # fmt: skip
    compact = [TrackerForward.of(s, sizes) for s in steps]
    for a, o in enumerate(tr.design.offsets):
        phi, xp, xf, Pp, Pf = (np.array(m) for m in zip(*(c.axis(a) for c in compact), strict=True))
        xs, Ps = rts(phi, xp, Pp, xf, Pf)
        n = sizes[a]
        np.testing.assert_allclose(xs, full_x[:, o : o + n], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(Ps, full_P[:, o : o + n, o : o + n], rtol=1e-7, atol=1e-9)


def test_error_steps_never_make_a_static_sigma_collapse() -> None:
    """A static antenna whose slow error steps by 3 m every 5 min: each step restarts the
    error state, and without a floor every restart would count as a fresh sample of the
    error (P ~ sigma_u^2 / n). The served variance stays at least the variance of the slow
    error's time average over the session."""
    rng = np.random.default_rng(8)
    tr = Tracker(_design(MotionKind.STATIC))
    level = np.zeros(3)
    for k in range(3600):
        if k and k % 300 == 0:
            level = level + rng.choice([-3.0, 3.0], 3)
        tr.step(1.0, _z(level + rng.normal(0.0, SIGMA_P_M, 3), np.full(3, np.nan)), R)
    assert tr.counters.error_resets >= 5
    slow = tr.design.error[0].slow
    assert slow is not None
    floor = slow.mean_variance_m2(3599.0)
    served = tr.reported_position_var_m2
    assert np.all(served >= floor * (1 - 1e-12))
    assert np.all(np.diag(tr.position_cov_m2) < floor)  # the floor is what holds here


def test_a_dropped_doppler_is_reported_as_a_finite_rejected_row() -> None:
    """The step's report (its NIS goes into the MARKOVGPS JSON) stays finite when a Doppler
    velocity is dropped by its own tests."""
    rng = np.random.default_rng(7)
    tr = Tracker(_design(MotionKind.KINEMATIC))
    for k in range(20):
        vel = rng.normal(0.0, SIGMA_V_MPS, 3) + (np.array([170.0, 0.0, 0.0]) if k == 15 else 0.0)
        step = tr.step(1.0, _z(rng.normal(0.0, SIGMA_P_M, 3), vel), R)
        if k == 15:
            assert step.weight[1] == 0.0 and step.t[1] > 8.0
        assert math.isfinite(step.nis), k


def test_stated_multipath_of_a_standing_antenna_is_one_error_over_the_stop() -> None:
    """A car drives north at 10 m/s and brakes to a stop, its receiver stating 30 m sigmas
    (urban multipath), then stands 100 s with its fixes 40 m north of it: one reflection,
    not 100 independent errors. Given the stated part of r, the stop's fixes count as a
    few samples of it (n epochs into the stop, r_p grows n-fold: ln(100) + 0.6 = 5 samples'
    worth): the estimate moves less than a third as far as when the same variance is taken
    as white, and its claimed sigma covers the error it makes, which the white one's does
    not. Moving, the stated variance stays white: the two trackers are identical until the
    stop."""
    stated_m2 = 30.0**2
    r = R.copy()
    r[0::2] += stated_m2
    excess = np.full(3, stated_m2)
    rng = np.random.default_rng(9)
    held, white = Tracker(_design(MotionKind.KINEMATIC)), Tracker(_design(MotionKind.KINEMATIC))
    speed = np.concatenate([np.full(55, 10.0), [8.0, 6.0, 4.0, 2.0], np.zeros(101)])  # m/s
    north = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]))])
    for k in range(len(speed)):
        pos = np.array([0.0, north[k], 0.0])
        if speed[k] > 0.0:
            pos += rng.normal(0.0, 30.0, 3)
        else:
            pos += np.array([0.0, 40.0, 0.0]) + rng.normal(0.0, 2.0, 3)
        vel = np.array([0.0, speed[k], 0.0]) + rng.normal(0.0, SIGMA_V_MPS / 3.0, 3)
        held.step(1.0, _z(pos, vel), r, excess)
        white.step(1.0, _z(pos, vel), r)
        if speed[k] > 0.0:
            np.testing.assert_array_equal(held.x, white.x)
    err_held, err_white = held.position_m[1] - north[-1], white.position_m[1] - north[-1]
    assert err_white > 20.0 and err_held < err_white / 3.0
    assert abs(err_held) < 2.0 * math.sqrt(held.reported_position_var_m2[1])
    assert abs(err_white) > 2.0 * math.sqrt(white.reported_position_var_m2[1])


def _walking_north(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) true positions and Doppler velocities of an antenna walking north at 1.5 m/s."""
    truth = np.zeros((n, 3))
    truth[:, 1] = 1.5 * np.arange(n)
    vel = np.tile([0.0, 1.5, 0.0], (n, 1)) + rng.normal(0.0, SIGMA_V_MPS, (n, 3))
    return truth, vel


def _gap_then_a_bad_fix(
    n: int, rng: np.random.Generator, scatter_m: float = 0.0
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Walking north (:func:`_walking_north`): true positions (n, 3) and each epoch's z (6,):
    no fix over epochs 30-37, the fix of 38 200 m south, the later horizontal fixes
    scattering by ``scatter_m`` (1 sigma) more."""
    truth, vel = _walking_north(n, rng)
    zs = []
    for k in range(n):
        if 30 <= k < 38:
            zs.append(np.full(6, np.nan))
            continue
        pos = truth[k] + rng.normal(0.0, SIGMA_P_M, 3)
        if k == 38:
            pos[1] -= 200.0
        elif k > 38 and scatter_m > 0.0:
            pos[:2] += rng.normal(0.0, scatter_m, 2)
        zs.append(_z(pos, vel[k]))
    return truth, zs


def test_one_bad_fix_after_an_outage_does_not_overrule_the_doppler() -> None:
    """After 8 s without fixes, the first fix lies 200 m off while the Doppler goes on as
    before. That fix is no nearer the motion predicted without the Doppler than the one
    with it, so it cannot show the Doppler wrong: the velocity stays the Doppler's (taken
    as a contradicted Doppler, the fix's jump became a velocity of 40 m/s), and the fixes
    after it bring the position back."""
    truth, zs = _gap_then_a_bad_fix(60, np.random.default_rng(21))
    tr = Tracker(_design(MotionKind.KINEMATIC))
    for k, z in enumerate(zs):
        step = tr.step(1.0, z, R)
        if k == 38:
            assert step.weight[3] == 1.0  # the Doppler taken
        assert abs(tr.velocity_mps[1] - 1.5) < 3.0, k
    assert abs(tr.position_m[1] - truth[-1, 1]) < 3.0


def test_scattered_fixes_all_on_one_side_restart_the_position() -> None:
    """The estimate is 150 m south of the antenna (as after a bad fix), and the fixes
    scatter by 30 m: never within confirm_m of each other, so no three confirm a jump. All
    on one side, drift_epochs of them in a row restart the position at their median
    offset: the estimate is back among the fixes. Outliers on both sides (40 m north and
    south in turn) restart nothing: the Doppler carries the estimate through them."""
    rb = _design(MotionKind.KINEMATIC).robust
    assert rb.drift_epochs <= 20 - rb.break_epochs
    for one_sided in (True, False):
        rng = np.random.default_rng(22)
        truth, vel = _walking_north(40, rng)
        tr = Tracker(_design(MotionKind.KINEMATIC))
        for k in range(40):
            pos = truth[k] + rng.normal(0.0, SIGMA_P_M, 3)
            if k >= 20 and one_sided:
                pos += np.array([0.0, 150.0, 0.0]) + rng.normal(0.0, 30.0, 3)
            elif k >= 20:
                pos += np.array([0.0, 40.0 if k % 2 else -40.0, 0.0])
            tr.step(1.0, _z(pos, vel[k]), R)
        if one_sided:  # within the fixes' own scatter (2 sigma) of their centre
            assert tr.counters.reinits >= 1
            assert abs(tr.position_m[1] - truth[-1, 1] - 150.0) < 60.0
        else:
            assert tr.counters.reinits == 0
            assert abs(tr.position_m[1] - truth[-1, 1]) < 3.0


def test_an_unmeasured_climb_rate_stays_a_road_vehicles() -> None:
    """NMEA gives no climb rate: driving, the height is its fixes. With the heights of a
    few satellites (50 m of noise, where the model expects a metre) the vertical velocity,
    bounded by the axis's speed limit, stays within a few of it and the served height
    within 30 % of the raw heights' error; unbounded, the velocity runs to tens of m/s
    and the height is served worse than raw."""
    rng = np.random.default_rng(23)
    truth, vel = _walking_north(120, rng)
    truth[:, 1] *= 8.0  # a car at 12 m/s
    vel[:, 1] *= 8.0
    vel[:, 2] = np.nan
    heights = rng.normal(0.0, 50.0, 120)
    raw_rms = float(np.sqrt(np.mean(heights**2)))
    for limit in (3.0, None):
        design = _design(MotionKind.KINEMATIC)
        up = dataclasses.replace(design.motion[2], max_speed_mps=limit)
        design = dataclasses.replace(design, motion=(design.motion[0], design.motion[1], up))
        tr = Tracker(design)
        climb, served = [], []
        for k in range(120):
            pos = truth[k] + rng.normal(0.0, SIGMA_P_M, 3)
            pos[2] = heights[k]
            tr.step(1.0, _z(pos, vel[k]), R)
            climb.append(abs(tr.velocity_mps[2]))
            served.append(tr.position_m[2])
        served_rms = float(np.sqrt(np.mean(np.square(served))))
        if limit is not None:
            assert max(climb) < 10.0 * limit and served_rms < 1.3 * raw_rms
        else:
            assert max(climb) > 10.0 * 3.0 and served_rms > 1.3 * raw_rms


def test_a_start_from_a_fix_the_next_one_does_not_confirm_starts_again() -> None:
    """A cold start: the receiver's first fix is 25 m off, the next ones are on the
    antenna. The start's fix awaits confirmation: the next fix, beyond break_sigma of it,
    starts the filter again there (counted in ``reinits``) instead of being rejected as an
    outlier of a start nobody confirmed. A start the next fix confirms restarts nothing."""
    for first_offset_m, restarts in ((25.0, 1), (0.0, 0)):
        rng = np.random.default_rng(24)
        tr = Tracker(_design(MotionKind.KINEMATIC))
        for k in range(10):
            pos = rng.normal(0.0, SIGMA_P_M, 3)
            if k == 0:
                pos[0] += first_offset_m
            tr.step(1.0, _z(pos, rng.normal(0.0, SIGMA_V_MPS, 3)), R)
            if k >= 1:
                assert abs(tr.position_m[0]) < 3.0, (first_offset_m, k)
        assert tr.counters.reinits == restarts


def test_an_estimate_one_fix_moved_after_a_gap_awaits_the_next_fix() -> None:
    """After 8 s without fixes the prediction is so uncertain that the first fix, 200 m
    off, moves the estimate in full; the fixes after it scatter by 30 m about the antenna
    (a cold receiver with three satellites), too widely to confirm each other. The estimate
    then rests on one fix, as at a start: the next fix beyond break_sigma of it starts the
    filter again from itself, so the estimate is back among the fixes at once instead of
    held at the bad fix, claiming metres, until drift_epochs of them agree."""
    truth, zs = _gap_then_a_bad_fix(50, np.random.default_rng(25), scatter_m=30.0)
    tr = Tracker(_design(MotionKind.KINEMATIC))
    moved = False
    for k, z in enumerate(zs):
        before = tr.position_m[1]
        tr.step(1.0, z, R)
        if k == 38:
            moved = abs(tr.position_m[1] - before) > 100.0
        elif k > 38:  # 3.3 sigmas of the fixes' scatter
            assert abs(tr.position_m[1] - truth[k, 1]) < 100.0, k
    assert moved  # the situation the rule is for: the bad fix was taken
