"""The sim: receiver: real NMEA bytes, seeded, paced, with its truth available."""

from __future__ import annotations

import itertools
import math

import pytest
from conftest import StepClock

from markovgps.drivers.decoder import StreamDecoder
from markovgps.drivers.epoch import Epoch, FixMode
from markovgps.drivers.sources import open_source
from markovgps.drivers.sources.sim import SIM_SITE, SimSource
from markovgps.drivers.sources.uri import SimSettings, parse


def _epochs(uri: str, n: int) -> tuple[list[Epoch], SimSource]:
    src = open_source(uri)
    assert isinstance(src, SimSource) and not src.live
    src.open()
    dec = StreamDecoder(src.path)
    out: list[Epoch] = []
    while len(out) < n:
        chunk = src.read(1.0)
        assert chunk is not None and chunk.data.startswith(b"$GPGGA")
        out += [r for r in dec.feed(chunk.data, chunk.rx_time_s) if isinstance(r, Epoch)]
    assert dec.counters.bad_checksums == 0 and dec.counters.bytes_discarded == 0
    return out, src


def test_sim_emits_decodable_nmea_one_epoch_per_second_with_truth() -> None:
    epochs, src = _epochs("sim:?seed=5&speed=inf", 30)
    times = [e.time_s for e in epochs]
    assert all(t is not None for t in times)
    assert all(b - a == 1.0 for a, b in itertools.pairwise(times))  # type: ignore[operator]
    for e in epochs:
        assert e.mode == FixMode.FIX_3D and e.sigmas is not None and e.sigmas.lat_m
        truth = src.truth(e.time_s or 0.0)
        assert truth is not None
        # static: the truth is the site; the fix is metres from it, not kilometres
        assert abs(truth[0] - SIM_SITE[0]) < 1e-9 and abs(truth[1] - SIM_SITE[1]) < 1e-9
        assert e.lat_deg is not None and abs(e.lat_deg - SIM_SITE[0]) < 1e-4


def test_sim_is_seeded() -> None:
    a, _ = _epochs("sim:?seed=9&speed=inf", 5)
    b, _ = _epochs("sim:?seed=9&speed=inf", 5)
    c, _ = _epochs("sim:?seed=10&speed=inf", 5)
    key = [(e.lat_deg, e.lon_deg, e.alt_msl_m) for e in a]
    assert key == [(e.lat_deg, e.lon_deg, e.alt_msl_m) for e in b]
    assert key != [(e.lat_deg, e.lon_deg, e.alt_msl_m) for e in c]


def test_sim_paces_real_time_times_speed() -> None:
    device = parse("sim:?seed=1&speed=4")
    assert isinstance(device.settings, SimSettings)
    clock = StepClock()
    src = SimSource(device.settings, clock=clock)
    src.open()
    for _ in range(9):
        assert src.read(10.0) is not None
    assert math.isclose(sum(clock.waits), 8 / 4.0)  # 8 intervals of 1 s at 4x
    assert src.read(0.1) is None  # not due yet: waits at most the timeout


def test_sim_moves_when_driving() -> None:
    epochs, src = _epochs("sim:?seed=2&motion=drive&speed=inf", 120)
    first = src.truth(epochs[0].time_s or 0.0)
    last = src.truth(epochs[-1].time_s or 0.0)
    assert first is not None and last is not None
    assert abs(last[0] - first[0]) + abs(last[1] - first[1]) > 1e-4  # moved > ~10 m


def test_city_drive_is_the_core_simulation_in_nmea() -> None:
    """sim:?motion=city is core.simulation's realistic drive: the decoded fixes are the
    simulated ones (to the NMEA resolution), outages are epochs without a fix, and the
    source's truth is the simulated antenna."""
    from markovgps.core.frames import LocalFrame
    from markovgps.core.simulation import simulate_city_drive

    n = 1200
    epochs, src = _epochs("sim:?seed=7&motion=city&speed=inf", n)
    block = simulate_city_drive(7, n)
    frame = LocalFrame(*SIM_SITE)
    assert [e.has_position for e in epochs[:n]] == list(block.fix)
    assert (~block.fix).any()
    for k in range(0, n, 7):
        e = epochs[k]
        truth = src.truth(e.time_s or 0.0)
        assert truth is not None
        assert frame.enu_of(*truth) == pytest.approx(tuple(block.true_pos_m[k]), abs=1e-6)
        if not block.fix[k]:
            assert e.mode <= FixMode.NO_FIX
            continue
        assert e.lat_deg is not None and e.lon_deg is not None and e.alt_hae_m is None
        height = e.heights_m()[0]
        assert height is not None
        east, north, up = frame.enu_of(e.lat_deg, e.lon_deg, height)
        assert (east, north) == pytest.approx(tuple(block.pos_m[k, :2]), abs=1e-3)
        assert up == pytest.approx(block.pos_m[k, 2], abs=1e-3)
        assert e.speed_mps == pytest.approx(math.hypot(*block.vel_mps[k, :2]), abs=1e-3)
