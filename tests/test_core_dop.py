"""Dilutions of precision from the satellite geometry against a case solved by hand."""

from __future__ import annotations

import math

import pytest

from markovgps.core.dop import geometry_dops


def test_zenith_and_three_on_the_horizon() -> None:
    # G^T G = diag(1.5, 1.5) (east, north) and [[1, 1], [1, 4]] (up, clock): Q_ee = Q_nn = 2/3,
    # Q_uu = 4/3, Q_tt = 1/3
    dops = geometry_dops([(0.0, 90.0), (0.0, 0.0), (120.0, 0.0), (240.0, 0.0)])
    assert dops is not None
    expected = {
        "xdop": math.sqrt(2 / 3), "ydop": math.sqrt(2 / 3), "vdop": math.sqrt(4 / 3),
        "tdop": math.sqrt(1 / 3), "hdop": math.sqrt(4 / 3), "pdop": math.sqrt(8 / 3),
        "gdop": math.sqrt(3),
    }  # fmt: skip
    for name, value in expected.items():
        assert getattr(dops, name) == pytest.approx(value, rel=1e-12), name


def test_too_few_or_degenerate_geometries_give_none() -> None:
    assert geometry_dops([(0.0, 90.0), (0.0, 0.0), (120.0, 0.0)]) is None
    assert geometry_dops([(10.0, 45.0)] * 5) is None  # one direction: position undetermined
