"""A receiver's stated sigmas as the tracker's error scale (core/measurement.py,
:func:`stated_position_variances`): a receiver that states its true, large error gains
from the Doppler; one that states nothing, or less than the model, keeps today's R; a jump
the Doppler contradicts is down-weighted, not a restart."""

from __future__ import annotations

import numpy as np

from markovgps.core.measurement import stated_position_variances
from markovgps.core.models import ErrorModel
from markovgps.core.tracker import ErrorComponents, Motion, MotionKind, Tracker, TrackerDesign

SIGMA_P_M, SIGMA_V_MPS = 0.3, 0.05
R = np.array([SIGMA_P_M**2, SIGMA_V_MPS**2] * 3)
#: The receiver's true (and stated) white position error, m: urban multipath.
TRUE_SIGMA_M = 6.0
SPEED_MPS = 10.0


def _design() -> TrackerDesign:
    m = Motion(MotionKind.KINEMATIC)
    e = ErrorComponents(slow=ErrorModel(5e-4, 1.5), fast_sigma_m=0.0)
    return TrackerDesign((m, m, m), (e, e, e))


def _error_var(design: TrackerDesign) -> tuple[float, ...]:
    return tuple(e.variance_m2 for e in design.error)


def _drive(stated: tuple[float, ...] | None, n: int = 400, seed: int = 5) -> np.ndarray:
    """Served horizontal errors (n,) of a tracker on a straight 10 m/s drive whose fixes
    have white errors of TRUE_SIGMA_M and Doppler errors of SIGMA_V_MPS."""
    rng = np.random.default_rng(seed)
    design = _design()
    tr = Tracker(design)
    r = stated_position_variances(R, stated, _error_var(design))
    out = np.empty(n)
    for k in range(n):
        truth = np.array([SPEED_MPS * k, 0.0, 0.0])
        z = np.empty(6)
        z[0::2] = truth + rng.normal(0.0, TRUE_SIGMA_M, 3)
        z[1::2] = np.array([SPEED_MPS, 0.0, 0.0]) + rng.normal(0.0, SIGMA_V_MPS, 3)
        tr.step(1.0, z, r)
        out[k] = float(np.hypot(*(tr.position_m - truth)[:2]))
    return out


def test_a_receiver_stating_its_true_sigma_gains_over_one_stating_nothing() -> None:
    silent = _drive(None)[50:]
    stated = _drive((TRUE_SIGMA_M,) * 3)[50:]
    raw_rms = TRUE_SIGMA_M * np.sqrt(2.0)
    rms = {k: float(np.sqrt(np.mean(v**2))) for k, v in (("silent", silent), ("stated", stated))}
    # stating nothing, the configured 0.3 m white row makes the tracker follow the raw fix
    assert rms["silent"] > 0.7 * raw_rms
    # stating 6 m, the Doppler (5 cm/s a step) averages the fixes: the steady-state position
    # variance of a random walk of step variance q seen with r is about sqrt(q r), here
    # well under a metre even with the 1.5 m error state; 0.35 leaves room for its bias
    assert rms["stated"] < 0.35 * rms["silent"]


def test_stating_nothing_or_less_than_the_model_keeps_r() -> None:
    var = _error_var(_design())
    assert np.array_equal(stated_position_variances(R, None, var), R)
    # an RTK receiver stating 1 cm, or a receiver with one axis unknown
    assert np.array_equal(stated_position_variances(R, (0.01, 0.01, None), var), R)
    r = stated_position_variances(R, (TRUE_SIGMA_M, None, 1.0), var)
    assert r[0] == TRUE_SIGMA_M**2 - var[0]  # the stated total less the error state's
    assert np.array_equal(r[1:], R[1:])  # north unknown, up within the model, velocities
    # a receiver the model explains (within twice its total sigma) keeps R too
    model_total_m = np.sqrt(var[0] + R[0])
    near = stated_position_variances(R, (1.9 * model_total_m,) * 3, var)
    assert np.array_equal(near, R)


def test_a_jump_the_doppler_contradicts_is_downweighted_not_a_restart() -> None:
    rng = np.random.default_rng(6)
    design = _design()
    tr = Tracker(design)
    r = stated_position_variances(R, (TRUE_SIGMA_M,) * 3, _error_var(design))
    for k in range(200):
        truth = np.array([SPEED_MPS * k, 0.0, 0.0])
        z = np.empty(6)
        z[0::2] = truth + rng.normal(0.0, TRUE_SIGMA_M, 3)
        if k in (150, 151):  # two epochs of multipath, 40 m north
            z[2] += 40.0
        z[1::2] = np.array([SPEED_MPS, 0.0, 0.0]) + rng.normal(0.0, SIGMA_V_MPS, 3)
        before = tr.position_m.copy() + np.array([SPEED_MPS, 0.0, 0.0])
        step = tr.step(1.0, z, r)
        if k in (150, 151):
            # t = 40 / sqrt(36 + P) is about 6.5: a Huber weight of ~0.4, not a rejection
            assert 0.0 < step.weight[2] < 1.0
            # K ~ P / (P + r / w) with P of a metre or two: the estimate moves by ~1 m
            assert abs(tr.position_m[1] - before[1]) < 3.0
    assert tr.counters.reinits == 0 and tr.counters.error_resets == 0
