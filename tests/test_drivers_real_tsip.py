"""Real Trimble TSIP recordings (``real/trimble-tsip/``): a Copernicus II and a Thunderbolt.

The Copernicus II sends its fixes only as 0x8F-23 compact super packets (with 0x41, 0x46,
0x6D, 0x82 around them), the Thunderbolt as 0x8F-AB/AC timing super packets with its
surveyed position. Both antennas were static, both receivers send one fix per second.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest
from conftest import testdata

from markovgps.drivers.decoder import StreamDecoder
from markovgps.drivers.epoch import Epoch, FixMode, FixStatus

# The Thunderbolt's own surveyed position, as the data's README gives it (4 decimals, 0.1 m)
THUNDERBOLT_LAT_DEG, THUNDERBOLT_LON_DEG, THUNDERBOLT_HAE_M = -37.7852, 145.1254, 157.5


@pytest.fixture(scope="module")
def tsip_dir() -> Path:
    return testdata("real", "trimble-tsip")


def _epochs(path: Path) -> tuple[list[Epoch], StreamDecoder]:
    decoder = StreamDecoder(path.name)
    reports = decoder.feed(path.read_bytes()) + decoder.flush()
    return [r for r in reports if isinstance(r, Epoch)], decoder


def _one_per_second(epochs: list[Epoch]) -> None:
    times = [e.time_s for e in epochs if e.time_s is not None]
    assert len(times) == len(epochs)
    steps = {b - a for a, b in itertools.pairwise(times)}
    assert steps == {1.0}


def test_copernicus_compact_fixes_become_epochs(tsip_dir: Path) -> None:
    path = tsip_dir / "copernicus2.tsip"
    epochs, decoder = _epochs(path)
    frames = decoder.counters.frames["tsip"]
    assert decoder.counters.unparsed == 0
    # each second brings one 8F-23 among about 7 packets; a static antenna, 3-D all along
    assert len(epochs) >= frames // 8
    _one_per_second(epochs)
    assert all(e.mode == FixMode.FIX_3D and e.status == FixStatus.AUTONOMOUS for e in epochs)
    assert all(e.satellites_used and e.dops and e.dops.pdop for e in epochs)
    lats = [e.lat_deg for e in epochs if e.lat_deg is not None]
    heights = [e.alt_hae_m for e in epochs if e.alt_hae_m is not None]
    assert len(lats) == len(heights) == len(epochs)
    # an autonomous fix of a static antenna wanders by metres, not by hundreds of metres
    metres_per_deg = 111_320.0
    assert (max(lats) - min(lats)) * metres_per_deg < 100.0
    assert max(heights) - min(heights) < 100.0


def test_thunderbolt_timing_packets_give_its_surveyed_position(tsip_dir: Path) -> None:
    epochs, decoder = _epochs(tsip_dir / "thunderbolt.tsip")
    assert decoder.counters.unparsed == 0
    assert len(epochs) >= 100  # about 105 s of data
    _one_per_second(epochs)
    for e in epochs:
        assert (e.mode, e.status) == (FixMode.FIX_3D, FixStatus.TIME_ONLY)
        assert e.lat_deg is not None and e.lon_deg is not None and e.alt_hae_m is not None
        # the README rounds to 4 decimals (5e-5 deg) and 0.1 m
        assert math.isclose(e.lat_deg, THUNDERBOLT_LAT_DEG, abs_tol=5e-5)
        assert math.isclose(e.lon_deg, THUNDERBOLT_LON_DEG, abs_tol=5e-5)
        assert math.isclose(e.alt_hae_m, THUNDERBOLT_HAE_M, abs_tol=0.05)
