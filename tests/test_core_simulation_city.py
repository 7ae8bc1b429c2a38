"""The realistic simulated drive (core/simulation.py CitySimulator): its statistics match
issue 9's specification, measured on the simulated series themselves."""

from __future__ import annotations

import math

import numpy as np
import pytest

from markovgps.core.simulation import (
    REALISTIC_DRIVE,
    REALISTIC_EPOCHS,
    REALISTIC_ERROR,
    STOP_AND_GO_DRIVE,
    CitySimulator,
    simulate_city_drive,
)

SEED = 3


@pytest.fixture(scope="module")
def drive():  # type: ignore[no-untyped-def]
    return simulate_city_drive(SEED)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, length) of the runs of True in ``mask``."""
    edges = np.diff(np.concatenate(([0], mask.astype(int), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(int(a), int(b - a)) for a, b in zip(starts, ends, strict=True)]


def test_motion_bounds_and_consistency(drive) -> None:  # type: ignore[no-untyped-def]
    d = REALISTIC_DRIVE
    vel, acc = drive.true_vel_mps, drive.true_acc_mps2
    speed = np.hypot(vel[:, 0], vel[:, 1])
    assert speed.max() <= d.cruise_mps[1] + 1e-9
    assert speed.max() >= d.cruise_mps[0]
    heading = np.arctan2(vel[:, 1], vel[:, 0])
    tangential = np.where(speed > 0, (acc[:, 0] * np.cos(heading) + acc[:, 1] * np.sin(heading)), 0)
    assert tangential.max() <= d.accel_max_mps2 + 1e-9
    assert tangential.min() >= -d.brake_max_mps2 - 1e-9
    assert tangential.max() > 0.8 * d.accel_max_mps2 or tangential.min() < -0.8 * d.brake_max_mps2
    lateral = np.abs(acc[:, 0] * -np.sin(heading) + acc[:, 1] * np.cos(heading))
    assert lateral.max() <= d.turn_speed_mps**2 / d.turn_radius_m + 1e-9
    # the positions integrate the velocities: a trapezoid over 1 s is exact to a * dt^2 / 12
    step = np.diff(drive.true_pos_m, axis=0)
    mean_vel = 0.5 * (vel[1:] + vel[:-1])
    assert np.abs(step - mean_vel).max() <= (d.brake_max_mps2 + 1.6) / 12.0 + 0.5
    assert np.median(np.abs(step - mean_vel)) < 1e-6
    # stop-and-go: standing still for 20-40 s per leg, with 90-degree turns between legs
    stopped = _runs(speed < 1e-9)
    inner = [n for a, n in stopped if a > 0 and a + n < REALISTIC_EPOCHS]
    assert len(inner) >= 20
    assert min(inner) >= d.stop_s[0] - 1 and max(inner) <= d.stop_s[1] + 1
    assert np.all(drive.true_pos_m[:, 2] == 0.0)


def test_harder_manoeuvres() -> None:
    b = simulate_city_drive(SEED, 3600, STOP_AND_GO_DRIVE)
    speed = np.hypot(b.true_vel_mps[:, 0], b.true_vel_mps[:, 1])
    heading = np.arctan2(b.true_vel_mps[:, 1], b.true_vel_mps[:, 0])
    acc = b.true_acc_mps2
    tangential = np.where(speed > 0, acc[:, 0] * np.cos(heading) + acc[:, 1] * np.sin(heading), 0)
    assert tangential.max() <= 4.0 + 1e-9 and tangential.min() >= -8.0 - 1e-9
    assert tangential.min() < -6.0 and tangential.max() > 3.2


def _binomial_ok(count: int, n: int, p: float) -> bool:
    """Within 4.5 standard deviations of the binomial mean (a fixed seed: not a flaky bound)."""
    return abs(count - n * p) <= 4.5 * math.sqrt(n * p * (1 - p))


def test_outlier_rates(drive) -> None:  # type: ignore[no-untyped-def]
    e = REALISTIC_ERROR
    n = int(drive.fix.sum())
    assert _binomial_ok(int(drive.pos_outlier.sum()), n, e.position_outlier_rate)
    assert _binomial_ok(int(drive.vel_outlier.sum()), n, e.doppler_outlier_rate)
    err = drive.pos_m - drive.true_pos_m
    h = np.hypot(err[:, 0], err[:, 1])
    # an outlier is 20-80 m on top of a few metres of ordinary error
    assert h[drive.pos_outlier].min() > e.position_outlier_m[0] - 10.0
    assert h[drive.pos_outlier].max() < e.position_outlier_m[1] + 10.0
    assert np.nanmax(h[~drive.pos_outlier]) < 15.0
    verr = drive.vel_mps - drive.true_vel_mps
    clean = drive.fix & ~drive.vel_outlier
    assert np.std(verr[clean], axis=0) == pytest.approx([e.doppler_sigma_mps] * 3, rel=0.05)
    assert np.std(verr[drive.vel_outlier], axis=0) == pytest.approx(
        [e.doppler_outlier_sigma_mps] * 3, rel=0.35
    )


def test_outages_and_steps(drive) -> None:  # type: ignore[no-untyped-def]
    e = REALISTIC_ERROR
    outages = _runs(~drive.fix)
    assert 7 <= len(outages) <= 18  # 2 h / (7-15 min)
    assert all(e.outage_s[0] <= n <= e.outage_s[1] + 1 for _, n in outages)
    gaps = np.diff([a for a, _ in outages])
    assert gaps.min() >= e.outage_interval_s[0] - 1 and gaps.max() <= e.outage_interval_s[1] + 1
    assert np.isnan(drive.pos_m[~drive.fix]).all()
    step_at = np.flatnonzero(drive.steps)
    assert len(step_at) == pytest.approx(REALISTIC_EPOCHS / 1200, abs=2)
    assert np.diff(step_at).min() >= e.step_interval_s[0] - 1


def test_error_components_over_seeds() -> None:
    """The ordinary error (outliers and outages left out) has the specified variance: slow
    1.5 / 1.5 / 3 m, fast 0.7 m, white 0.3 m, plus the step level (bounded by 1.5 m), so
    per horizontal axis sqrt(1.5^2 + 0.7^2 + 0.3^2) = 1.68 m without the steps; the slow
    part varies over an hour, so this pools 20 seeds and bounds loosely."""
    rms = []
    for seed in range(20):
        b = simulate_city_drive(seed, 3600)
        err = (b.pos_m - b.true_pos_m)[b.fix & ~b.pos_outlier]
        rms.append(np.sqrt(np.mean(err**2, axis=0)))
    pooled = np.sqrt(np.mean(np.square(rms), axis=0))
    assert 1.5 < pooled[0] < 2.6 and 1.5 < pooled[1] < 2.6
    assert 2.3 < pooled[2] < 4.0


def test_blocks_give_the_same_session() -> None:
    whole = simulate_city_drive(5, 1800)
    sim = CitySimulator(5)
    parts = [sim.next_block(n) for n in (1, 599, 600, 600)]
    for name in ("pos_m", "vel_mps", "true_pos_m"):
        joined = np.concatenate([getattr(p, name) for p in parts])
        np.testing.assert_array_equal(joined, getattr(whole, name))
