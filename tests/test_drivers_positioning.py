"""RT17 measurement epochs become computed fixes: the positioner, the decoder, ``decode --spp``.

The recording is the static base of ``real/trimble-rt17`` (2014-07-06, 15 s epochs), whose
position RTKLIB puts at 33.1567 N, 117.0649 W with 3 m horizontal sigmas; our fixes must be
near it (within 5 sigma of their own covariance, and the SPP scatter of a few metres).
"""

from __future__ import annotations

import dataclasses
import json
import math
from datetime import date

import pytest
from rt17_data import rt17_file

from markovgps.core.errors import PositioningError
from markovgps.core.gnss.types import ObservationEpoch
from markovgps.daemon.commands.cli import main
from markovgps.drivers.decoder import StreamDecoder
from markovgps.drivers.epoch import Epoch, FixMode, FixStatus
from markovgps.drivers.positioning import Positioner
from markovgps.drivers.sky import Sky
from markovgps.drivers.trimble_records import RawMeasurementEpoch

BASE_LAT_DEG, BASE_LON_DEG = 33.1567, -117.0649
M_PER_DEG = 111_320.0


def _reports(spp: str) -> tuple[StreamDecoder, list[object]]:
    path = rt17_file("rt17e_20140706.rt17")
    decoder = StreamDecoder(str(path), spp=spp)  # a plain capture: the bytes, no times
    out: list[object] = [*decoder.feed(path.read_bytes()), *decoder.flush()]
    return decoder, out


def test_the_decoder_computes_fixes_for_a_stream_without_positions() -> None:
    decoder, reports = _reports("auto")
    raw = [r for r in reports if isinstance(r, RawMeasurementEpoch)]
    epochs = [r for r in reports if isinstance(r, Epoch)]
    skies = [r for r in reports if isinstance(r, Sky)]
    # every measurement epoch after the first four ephemerides have arrived is solved
    assert len(raw) == 88
    assert len(epochs) == len(skies) == decoder.positioner.counters["solved"]
    assert len(epochs) >= 80
    for e in epochs:
        assert e.mode == FixMode.FIX_3D and e.status == FixStatus.AUTONOMOUS
        assert e.protocol == "rt17-spp"
        assert e.position_cov_enu_m2 is not None and e.dops is not None
        assert e.lat_deg is not None and e.lon_deg is not None
        north_m = (e.lat_deg - BASE_LAT_DEG) * M_PER_DEG
        east_m = (e.lon_deg - BASE_LON_DEG) * M_PER_DEG * math.cos(math.radians(BASE_LAT_DEG))
        cov = e.position_cov_enu_m2
        # the base is known to ~10 m (four digits of degrees); the fix to its covariance
        assert abs(north_m) < 15.0 + 5 * math.sqrt(cov[1][1])
        assert abs(east_m) < 15.0 + 5 * math.sqrt(cov[0][0])
        assert e.time_s is not None
    # GPS week 1800, 2014-07-06 09:44-10:06 GPST, 16 leap seconds
    assert 1_404_639_854 < epochs[0].time_s < epochs[-1].time_s < 1_404_641_200  # type: ignore[operator]
    assert all(s.satellites_used == e.satellites_used for s, e in zip(skies, epochs, strict=True))


def test_spp_off_leaves_the_stream_as_received() -> None:
    _, reports = _reports("off")
    assert not [r for r in reports if isinstance(r, Epoch | Sky)]
    with pytest.raises(ValueError, match="spp must be one of"):
        StreamDecoder("x", spp="sometimes")


def test_week_comes_from_ephemerides_then_date_then_configuration() -> None:
    _, reports = _reports("off")
    raw = next(r for r in reports if isinstance(r, RawMeasurementEpoch))
    assert Positioner("x").observation_epoch(raw).gps_week is None
    assert Positioner("x", date_hint=date(2014, 7, 6)).observation_epoch(raw).gps_week == 1800
    assert Positioner("x", gps_week=1800).observation_epoch(raw).gps_week == 1800
    with_eph = Positioner("x", date_hint=date(2000, 1, 1))
    for r in reports:
        if not isinstance(r, RawMeasurementEpoch):
            with_eph.feed(r)
    assert with_eph.observation_epoch(raw).gps_week == 1800  # the ephemerides win
    with pytest.raises(PositioningError, match=r"--date YYYY-MM-DD"):
        Positioner("x").position(ObservationEpoch(None, raw.receive_tow_s, ()))


def test_decode_spp_prints_tpv_and_sky(capsys: pytest.CaptureFixture[str]) -> None:
    path = rt17_file("rt17e_20140706.rt17")
    assert main(["decode", str(path), "--spp"]) == 0
    objects = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    tpvs = [o for o in objects if o["class"] == "TPV"]
    skies = [o for o in objects if o["class"] == "SKY"]
    assert len(tpvs) == len(skies) >= 80
    first = tpvs[0]
    assert first["mode"] == 3 and str(first["time"]).startswith("2014-07-06T09:4")
    assert abs(float(first["lat"]) - BASE_LAT_DEG) < 1e-3  # type: ignore[arg-type]
    assert abs(float(first["lon"]) - BASE_LON_DEG) < 1e-3  # type: ignore[arg-type]
    assert all(k in first for k in ("epx", "epy", "epv", "altHAE"))
    assert all(sat["used"] for sat in skies[0]["satellites"])  # type: ignore[attr-defined]
    assert main(["decode", str(path)]) == 1  # without --spp: no position record, no epoch
    captured = capsys.readouterr()
    assert captured.out == "" and "--spp" in captured.err


def test_bad_measurements_are_counted_not_raised() -> None:
    _, reports = _reports("off")
    positioner = Positioner("x")
    for r in reports:
        if not isinstance(r, RawMeasurementEpoch):
            positioner.feed(r)
    raw = next(r for r in reports if isinstance(r, RawMeasurementEpoch))
    broken = dataclasses.replace(
        raw,
        measurements=tuple(
            dataclasses.replace(m, l1_pseudorange_m=math.nan) for m in raw.measurements
        ),
    )
    assert positioner.feed(broken) is None
    assert positioner.counters["unsolved"] == 1
    obs = positioner.observation_epoch(raw)
    # C/A on L1 (FLAGS2 bit 0 clear in this file) is C1; the Doppler keeps RT17's sign
    assert all(s.c1_m is not None and s.p1_m is None for s in obs.satellites)
    assert [s.d1_hz for s in obs.satellites] == [m.l1_doppler_hz for m in raw.measurements]
