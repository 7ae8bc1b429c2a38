"""core/velocity_source.py: a Doppler velocity against the fix's own backward difference."""

from __future__ import annotations

import numpy as np

from markovgps.core.velocity_source import DerivedVelocityTest

N = 400  # 1 Hz intervals: several times min_intervals


def _standing_fixes(seed: int, white_m: float = 0.1) -> np.ndarray:
    """(N, 2) east/north fixes of a standing antenna, m: a slow wander (a random walk of
    5 cm a step) plus white noise (0.1 m: the Copernicus II's 1 s steps are 0.12 m)."""
    rng = np.random.default_rng(seed)
    wander = np.cumsum(rng.normal(0.0, 0.05, (N, 2)), axis=0)
    return wander + rng.normal(0.0, white_m, (N, 2))


def _run(fixes: np.ndarray, vel: np.ndarray) -> DerivedVelocityTest:
    test = DerivedVelocityTest()
    for k in range(len(fixes)):
        test.update(float(k), *map(float, fixes[k]), *map(float, vel[k]))
    return test


def _backward_difference(fixes: np.ndarray, deadband_mps: float) -> np.ndarray:
    """The velocity such a receiver reports: (p_k - p_{k-1}) / 1 s, zero below the deadband."""
    vel = np.vstack([np.zeros((1, 2)), np.diff(fixes, axis=0)])
    vel[np.hypot(vel[:, 0], vel[:, 1]) < deadband_mps] = 0.0
    return vel


def test_a_doppler_velocity_at_a_standing_antenna_is_kept() -> None:
    for seed in range(5):
        fixes = _standing_fixes(seed)
        doppler = np.random.default_rng(100 + seed).normal(0.0, 0.05, (N, 2))
        test = _run(fixes, doppler)
        assert not test.derived and test.derived_epochs == 0
        shares = test.shares
        assert shares is not None and abs(shares[0]) < 0.2  # explains nothing of the noise


def test_the_fix_difference_is_found_with_or_without_a_deadband() -> None:
    for deadband in (0.0, 0.3):
        for seed in range(5):
            fixes = _standing_fixes(seed)
            test = _run(fixes, _backward_difference(fixes, deadband))
            assert test.derived
            # decided once min_intervals were counted, not at the end
            assert test.derived_epochs >= N - 2 * test.min_intervals
    # single-point noise (0.3 m): its differences are often faster than slow_mps, so
    # fewer intervals count, and the verdict comes later
    fixes = _standing_fixes(0, white_m=0.3)
    assert _run(fixes, _backward_difference(fixes, 0.0)).derived


def test_a_creeping_antenna_with_precise_fixes_keeps_its_doppler() -> None:
    """RTK-like fixes (2 cm) of an antenna creeping at up to 0.3 m/s: the fix displacement is
    the motion, which the interval's mean Doppler velocity explains at least as well as the
    end's."""
    rng = np.random.default_rng(7)
    t = np.arange(N, dtype=float)
    speed = 0.3 * np.sin(2 * np.pi * t / 40.0)  # turning round every 20 s
    true_vel = np.stack([speed, 0.5 * speed], axis=1)
    pos = np.vstack([np.zeros((1, 2)), np.cumsum(0.5 * (true_vel[1:] + true_vel[:-1]), axis=0)])
    fixes = pos + rng.normal(0.0, 0.02, (N, 2))
    doppler = true_vel + rng.normal(0.0, 0.02, (N, 2))
    test = _run(fixes, doppler)
    assert not test.derived
    shares = test.shares
    assert shares is not None and shares[1] >= shares[0] > 0.5


def test_the_verdict_returns_when_the_velocity_becomes_a_doppler_one() -> None:
    fixes = _standing_fixes(11)
    derived = _backward_difference(fixes, 0.0)
    doppler = np.random.default_rng(12).normal(0.0, 0.05, (N, 2))
    test = DerivedVelocityTest(window=100.0)
    verdicts = []
    for k in range(2 * N):
        vel = derived[k] if k < N else doppler[k - N]
        fix = fixes[k % N] + (0.0 if k < N else 1.0)
        verdicts.append(test.update(float(k), *map(float, fix), *map(float, vel)))
    assert verdicts[N - 1] and not verdicts[-1]


def test_outliers_gaps_and_missing_velocities_are_not_counted() -> None:
    test = DerivedVelocityTest()
    test.update(0.0, 0.0, 0.0, 0.0, 0.0)
    test.update(1.0, 30.0, 0.0, 30.0, 0.0)  # a 30 m jump: an outlier, not creeping
    test.update(5.0, 0.5, 0.0, 0.5, 0.0)  # after a 4 s gap
    test.update(6.0, 0.7, 0.0, float("nan"), float("nan"))  # no velocity
    test.update(7.0, 0.9, 0.0, 0.2, 0.0)  # follows an epoch without one
    assert test.shares is None and not test.derived
