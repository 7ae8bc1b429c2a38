"""From fixes to error series: time grid, reference position, frames (core/calibration.py)."""

from __future__ import annotations

import numpy as np
import pytest
from gm_series import MARKER, TABLE2, static_session

from markovgps.core.calibration import calibrate_session, error_series, regularise
from markovgps.core.errors import ModelError
from markovgps.core.frames import LocalFrame, geodetic_to_ecef


def test_regularise_bins_jitter_duplicates_and_gaps() -> None:
    rng = np.random.default_rng(30)
    slots = np.delete(np.arange(1000), [10, 11, 12, 500])  # four missing epochs
    times = 100.0 + slots + rng.uniform(-0.2, 0.2, slots.size)  # time-tag jitter
    times = np.append(times, [100.0 + 20.05, 100.0 + 700.4])  # two extra fixes in used slots
    values = np.append(slots.astype(float), [1000.0, 3000.0])[:, None]
    shuffle = rng.permutation(times.size)
    grid = regularise(times[shuffle], values[shuffle])
    assert grid.dt_s == pytest.approx(1.0, abs=0.02)
    assert grid.valid.size == 1000 and grid.missing == 4
    assert not grid.valid[[10, 11, 12, 500]].any()
    assert grid.merged == 2 and grid.off_grid == 1  # 700.4 is 0.4 slots from its slot
    assert grid.values[20, 0] == pytest.approx((20.0 + 1000.0) / 2)
    assert grid.values[400, 0] == 400.0


def test_regularise_rejects_degenerate_input() -> None:
    with pytest.raises(ModelError):
        regularise(np.array([1.0]), np.array([[0.0]]))
    with pytest.raises(ModelError):
        regularise(np.array([5.0, 5.0]), np.array([[0.0], [1.0]]))


def _geodetic(enu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return LocalFrame(*MARKER).to_geodetic(enu[:, 0], enu[:, 1], enu[:, 2])


def test_error_series_is_about_the_mean_in_enu_and_ecef() -> None:
    rng = np.random.default_rng(31)
    offsets = rng.normal(0.0, 30.0, (500, 3)) + np.array([5.0, -3.0, 8.0])
    lat, lon, alt = _geodetic(offsets)
    times = np.arange(500.0)
    enu = error_series(times, lat, lon, alt)
    assert enu.axes == ("east", "north", "up")
    # the reference is the mean of the fixes: the mean offset from the marker
    ref_offset = LocalFrame(*MARKER).to_enu(*enu.reference)
    assert np.allclose(ref_offset, offsets.mean(axis=0), atol=1e-3)
    assert np.allclose(enu.grid.values, offsets - offsets.mean(axis=0), atol=1e-3)
    ecef = error_series(times, lat, lon, alt, frame="ecef")
    assert ecef.axes == ("x", "y", "z")
    xyz = np.column_stack(geodetic_to_ecef(lat, lon, alt))
    assert np.allclose(ecef.grid.values, xyz - xyz.mean(axis=0), atol=1e-3)


def test_median_reference_drops_gross_outliers() -> None:
    rng = np.random.default_rng(32)
    offsets = rng.normal(0.0, 10.0, (1000, 3))
    offsets[[100, 600]] += np.array([5000.0, 0.0, -3000.0])  # two wild fixes
    lat, lon, alt = _geodetic(offsets)
    times = np.arange(1000.0)
    robust = error_series(times, lat, lon, alt, reference="median")
    assert robust.outliers == 2 and not robust.grid.valid[[100, 600]].any()
    ref = LocalFrame(*MARKER).to_enu(*robust.reference)
    assert np.all(np.abs(ref) < 2.0)
    mean = error_series(times, lat, lon, alt)
    assert mean.outliers == 0 and abs(LocalFrame(*MARKER).to_enu(*mean.reference)[0]) > 5.0


def test_calibrate_session_runs_every_axis_in_order() -> None:
    rng = np.random.default_rng(33)
    times, enu = static_session(rng, 6 * 3600, white_sigma_m=(0.3, 0.3, 0.3))
    errors = error_series(times, *_geodetic(enu))
    seen: list[tuple[int, str]] = []
    result = calibrate_session(errors, on_axis=lambda i, name: seen.append((i, name)))
    assert seen == [(0, "east"), (1, "north"), (2, "up")]
    assert result.epochs == 6 * 3600
    assert result.duration_s == pytest.approx(6 * 3600 - 1, abs=1e-6)
    for axis, (beta, _) in zip(result.axes, TABLE2, strict=True):
        assert abs(axis.gm.beta_per_s / beta - 1.0) < 0.3
        assert axis.poles.size == 10 and len(axis.ar.fits) == 20
