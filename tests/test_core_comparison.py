"""The simulate comparison: honest figures, and the properties the paper's Table 3 rests on."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from markovgps.core.chi2 import chi2_cdf, chi2_quantile
from markovgps.core.measurement import GstScaler
from markovgps.core.studies.comparison import AXES, FILTERS, SCENARIOS, compare


def test_quasi_static_comparison_is_honest() -> None:
    result = compare(SCENARIOS["quasi-static"], list(range(1, 41)))
    for axis in AXES:
        s = result.scores[axis]
        for name in FILTERS:
            # achieved within the sampling error of the exact expectation
            assert abs(s[name].rms_m - s[name].predicted_rms_m) < 4.0 * s[name].rms_se_m, (
                axis,
                name,
            )
        aug, tuned, std = s["augmented"], s["standard_tuned"], s["standard"]
        assert abs(aug.nees - 1.0) < 4.0 * aug.nees_se
        assert std.nees > 20.0  # the standard filter's own P is wildly optimistic
        # the augmented filter is the optimal linear filter: no 2-state tuning beats it
        assert aug.predicted_rms_m <= tuned.predicted_rms_m <= std.predicted_rms_m
        assert s["smoother"].predicted_rms_m < aug.predicted_rms_m
        assert aug.predicted_rms_m < 0.4 * s["raw"].predicted_rms_m
        # and at this low dynamics the tuned 2-state filter comes within 10 % of it
        assert tuned.predicted_rms_m < 1.1 * aug.predicted_rms_m


def test_the_papers_velocity_model_gains_nothing_for_a_vehicle() -> None:
    """With H = [x + u, x' + u'] a road vehicle gains almost nothing over raw (MODEL.md 6),
    while a Doppler velocity keeps u separable."""
    # the 2-state tuning plays no part here: skip it (its R = the designer's)
    paper_sc, doppler_sc = SCENARIOS["vehicle-paper"], SCENARIOS["vehicle-doppler"]
    paper = compare(paper_sc, [1, 2], tuned_position_var=paper_sc.designer_standard_var()[0::2])
    doppler = compare(
        doppler_sc, [1, 2], tuned_position_var=doppler_sc.designer_standard_var()[0::2]
    )
    for axis in AXES:
        p, d = paper.scores[axis], doppler.scores[axis]
        assert p["augmented"].predicted_rms_m > 0.9 * p["raw"].predicted_rms_m
        assert d["augmented"].predicted_rms_m < 0.4 * d["raw"].predicted_rms_m


def test_simulate_cli_json_schema() -> None:
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "markovgps.daemon.commands.cli",
            "simulate",
            "--seeds",
            "2",
            "--json",
        ],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    doc = json.loads(out.stdout)
    assert doc["scenario"] == "quasi-static" and doc["seeds"] == 2 and doc["epochs"] == 7200
    assert doc["window_s"] == [1800.0, 7200.0]
    assert set(doc["axes"]) == {"x", "y", "z"}
    for axis in doc["axes"].values():
        assert set(axis) == set(FILTERS)
        assert set(axis["raw"]) >= {"rms_m"}
        for name in FILTERS[1:]:
            assert set(axis[name]) >= {"rms_m", "predicted_rms_m", "nees"}
            assert all(np.isfinite(v) for v in axis[name].values())


def test_chi2_quantiles() -> None:
    # known values: chi2(1) 0.95 = 3.841459, chi2(2) 0.99 = 9.210340, chi2(6) 0.9999 = 27.85634
    assert abs(chi2_quantile(0.95, 1) - 3.841459) < 1e-5
    assert abs(chi2_quantile(0.99, 2) - 9.210340) < 1e-5
    assert abs(chi2_quantile(0.9999, 6) - 27.85634) < 1e-4
    for dof in range(1, 7):
        assert abs(chi2_cdf(chi2_quantile(0.9, dof), dof) - 0.9) < 1e-10


def test_gst_scales_white_variance_relative_to_its_own_level() -> None:
    scaler = GstScaler((2.0, 2.0, 3.0), (0.1, 0.1, 0.2))
    nominal = scaler.nominal
    assert np.array_equal(scaler.variances(None, 1.0), nominal)
    assert np.allclose(scaler.variances((1.5, 1.5, 2.5), 1.0), nominal)  # defines the reference
    r = scaler.variances((4.5, 1.5, 2.5), 1.0)  # east GST three times its usual level
    assert 9.0 / 1.1 < r[0] / nominal[0] < 9.0 * 1.1  # quarter-octave steps
    assert np.allclose(r[1:], nominal[1:])
    r = scaler.variances((1000.0, 1.5, None), 1.0)  # absurd: clipped
    assert r[0] == nominal[0] * 16.0 and r[4] == nominal[4]


def test_steady_gst_gives_a_repeating_r() -> None:
    """Small wobbles of the receiver's GST leave R bit-for-bit the same (steady path)."""
    scaler = GstScaler((2.0, 2.0, 3.0), (0.1, 0.1, 0.2))
    rng = np.random.default_rng(3)
    rs = [
        scaler.variances(tuple(1.5 * (1.0 + 0.02 * rng.standard_normal()) for _ in range(3)), 1.0)
        for _ in range(200)
    ]
    assert len({r.tobytes() for r in rs[1:]}) == 1
