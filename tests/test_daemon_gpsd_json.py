"""gpsd JSON encoding and report builders, checked against gpsd's own regression output."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from markovgps.core.confidence import sphere_radius_m
from markovgps.daemon.service import gpsd_json
from markovgps.daemon.service.gpsd_json import FixUncertainty, dumps
from markovgps.drivers.epoch import Dops, Epoch, FixMode, FixStatus, ReceiverSigmas
from markovgps.drivers.sky import Satellite, Sky

# -- dumps ----------------------------------------------------------------------------------


def _gpsd_report_lines(root: Path) -> list[str]:
    lines = []
    for chk in sorted(root.glob("*/*.chk")):
        for line in chk.read_text(encoding="utf-8", errors="replace").splitlines():
            if line.startswith(('{"class":"TPV"', '{"class":"SKY"', '{"class":"GST"')):
                lines.append(line)
    return lines


def test_dumps_reproduces_every_gpsd_tpv_sky_gst_line(gpsd_testdata: Path) -> None:
    # gpsd's expected output, parsed to plain floats and written again, must come back
    # byte for byte: member order, fixed float formats, "-0" handling, nested satellites.
    lines = _gpsd_report_lines(gpsd_testdata)
    assert len(lines) > 1000
    mismatches = [line for line in lines if dumps(json.loads(line)) != line]
    assert mismatches == []


def test_dumps_puts_class_first_and_drops_unknown_values() -> None:
    obj = {"lon": 2.0, "mode": 3, "lat": 1.0, "class": "TPV", "epx": None, "epy": math.nan,
           "epv": math.inf, "speed": -math.inf, "device": "/dev/x"}  # fmt: skip
    text = dumps(obj)
    assert text == '{"class":"TPV","device":"/dev/x","mode":3,"lat":1.000000000,"lon":2.000000000}'


def test_dumps_formats_integers_given_for_float_members_and_fixes_negative_zero() -> None:
    text = dumps({"class": "TPV", "mode": 3, "lat": 1, "climb": -0.0001, "velD": -0.0004})
    assert text == '{"class":"TPV","mode":3,"lat":1.000000000,"climb":0.000,"velD":0.000}'


def test_dumps_keeps_unknown_classes_in_insertion_order_with_shortest_floats() -> None:
    text = dumps({"class": "FOO", "b": 0.1, "a": True, "c": [1, None, 2], "d": 'q"\u00e9'})
    assert text == '{"class":"FOO","b":0.1,"a":true,"c":[1,2],"d":"q\\"\\u00e9"}'
    assert text.isascii()


def test_dumps_rejects_values_json_cannot_hold() -> None:
    with pytest.raises(TypeError):
        dumps({"class": "TPV", "mode": object()})


@pytest.mark.parametrize(
    ("time_s", "expected"),
    [
        (1454505319.0, "2016-02-03T13:15:19.000Z"),
        (1454505319.9996, "2016-02-03T13:15:20.000Z"),
        (1454505319.0004, "2016-02-03T13:15:19.000Z"),
        (0.123, "1970-01-01T00:00:00.123Z"),
    ],
)
def test_iso8601_has_three_decimals_rounded(time_s: float, expected: str) -> None:
    assert gpsd_json.iso8601_ms(time_s) == expected


# -- TPV ------------------------------------------------------------------------------------

# First epoch of gpsd's nmea/isync.log: RMC 131519.00 (0.048 kn, status D), GGA (4153.85990 N,
# 08738.63638 W, quality 2, MSL 218.1 m, geoid -33.8 m), GSA (PDOP 1.62, HDOP 0.95, VDOP 1.31).
_ISYNC_EPOCH = Epoch(
    device="",
    time_s=1454505319.0,
    mode=FixMode.FIX_3D,
    status=FixStatus.DGPS,
    lat_deg=41 + 53.85990 / 60,
    lon_deg=-(87 + 38.63638 / 60),
    alt_msl_m=218.1,
    geoid_sep_m=-33.8,
    speed_mps=0.048 * 1852 / 3600,
    dops=Dops(hdop=0.95, vdop=1.31, pdop=1.62),
)


def test_tpv_matches_gpsd_for_a_dgps_nmea_epoch(gpsd_testdata: Path) -> None:
    chk = (gpsd_testdata / "nmea" / "isync.log.chk").read_text().splitlines()
    gpsd_line = next(line for line in chk if '"class":"TPV"' in line and '"sep"' in line)
    # magvar comes from gpsd's magnetic model, which we do not have.
    assert dumps(gpsd_json.tpv_object(_ISYNC_EPOCH)) == gpsd_line.replace('"magvar":-4.1,', "")


def test_tpv_autonomous_uses_gpsd_uere_and_leaves_status_out() -> None:
    epoch = Epoch(device="d", time_s=1.0e9, mode=FixMode.FIX_3D, status=FixStatus.AUTONOMOUS,
                  lat_deg=1.0, lon_deg=2.0, alt_hae_m=10.0,
                  dops=Dops(hdop=1.0, vdop=2.0, pdop=3.0))  # fmt: skip
    tpv = json.loads(dumps(gpsd_json.tpv_object(epoch)))
    assert "status" not in tpv
    assert (tpv["eph"], tpv["epv"], tpv["sep"]) == (19.0, 46.0, 57.0)
    assert tpv["alt"] == 10.0
    assert "altMSL" not in tpv


def test_tpv_2d_and_no_fix_members() -> None:
    base = Epoch(device="d", time_s=1.0e9, mode=FixMode.FIX_2D, lat_deg=1.0, lon_deg=2.0,
                 vel_enu_mps=(3.0, 4.0, 1.0), dops=Dops(vdop=2.0))  # fmt: skip
    tpv = json.loads(dumps(gpsd_json.tpv_object(base)))
    assert tpv["speed"] == 5.0
    assert tpv["track"] == pytest.approx(math.degrees(math.atan2(3.0, 4.0)), abs=1e-4)
    for member in ("climb", "velN", "velE", "velD", "epv", "geoidSep"):
        assert member not in tpv  # 3D-only members
    no_fix = Epoch(device="d", time_s=1.0e9, mode=FixMode.NO_FIX, lat_deg=1.0, lon_deg=2.0)
    assert json.loads(dumps(gpsd_json.tpv_object(no_fix))) == {
        "class": "TPV", "device": "d", "mode": 1, "time": "2001-09-09T01:46:40.000Z",
        "ept": 0.005,
    }  # fmt: skip


def test_tpv_3d_velocity_is_ned_and_simulated_status_overrides() -> None:
    epoch = Epoch(device="d", time_s=1.0e9, mode=FixMode.FIX_3D, lat_deg=1.0, lon_deg=2.0,
                  alt_hae_m=5.0, vel_enu_mps=(1.0, 2.0, 0.5))  # fmt: skip
    tpv = gpsd_json.tpv_object(epoch, status=FixStatus.SIMULATED, leap_s=18)
    assert (tpv["velN"], tpv["velE"], tpv["velD"], tpv["climb"]) == (2.0, 1.0, -0.5, 0.5)
    assert tpv["status"] == 8
    assert tpv["leapseconds"] == 18


def test_tpv_with_filter_uncertainty_uses_95_percent_figures() -> None:
    epoch = Epoch(device="d", time_s=1.0e9, mode=FixMode.FIX_3D, lat_deg=1.0, lon_deg=2.0,
                  alt_hae_m=5.0, dops=Dops(hdop=9.0))  # fmt: skip
    unc = FixUncertainty(sigma_e_m=1.0, sigma_n_m=1.0, sigma_u_m=2.0)
    tpv = gpsd_json.tpv_object(epoch, uncertainty=unc)
    assert tpv["epx"] == pytest.approx(1.959964)
    assert tpv["epv"] == pytest.approx(2 * 1.959964)
    assert tpv["eph"] == pytest.approx(math.sqrt(-2 * math.log(0.05)), rel=1e-6)
    assert tpv["sep"] == pytest.approx(sphere_radius_m([1.0, 1.0, 4.0]))


# -- GST, SKY, DEVICE, WATCH, VERSION, extension ----------------------------------------------


def test_gst_from_uncertainty_describes_the_covariance_ellipse() -> None:
    unc = FixUncertainty(sigma_e_m=1.0, sigma_n_m=2.0, sigma_u_m=3.0, cov_en_m2=0.5)
    gst = gpsd_json.gst_from_uncertainty(unc, device="d", time_s=1.0e9)
    cov_en = np.array([[1.0, 0.5], [0.5, 4.0]])
    values, vectors = np.linalg.eigh(cov_en)
    east, north = vectors[:, 1]
    orient = math.degrees(math.atan2(east, north)) % 180.0
    assert gst["major"] == pytest.approx(math.sqrt(values[1]))
    assert gst["minor"] == pytest.approx(math.sqrt(values[0]))
    assert gst["orient"] == pytest.approx(orient)
    assert (gst["lat"], gst["lon"], gst["alt"]) == (2.0, 1.0, 3.0)


def test_gst_object_none_when_empty_and_keeps_receiver_values() -> None:
    assert gpsd_json.gst_object(ReceiverSigmas(), device="d", time_s=1.0) is None
    gst = gpsd_json.gst_object(ReceiverSigmas(rms_m=11.0, lat_m=0.7, lon_m=0.49, alt_m=1.1),
                               time_s=1454505319.0)  # fmt: skip
    # isync.log's first GST as gpsd reports it
    assert dumps(gst) == ('{"class":"GST","time":"2016-02-03T13:15:19.000Z","rms":11.000,'
                          '"lat":0.700,"lon":0.490,"alt":1.100}')  # fmt: skip


def test_sky_object_rules() -> None:
    assert gpsd_json.sky_object(Sky(device="d", time_s=1.0)) is None
    only_used = gpsd_json.sky_object(Sky(device="", time_s=None, satellites_used=7))
    assert only_used == {"class": "SKY", "device": None, "time": None, "uSat": 7}
    sats = (Satellite("GP", 5, 34.0, 60.0, 48.0, True), Satellite("GP", 7, 0.0, 400.0))
    sky = json.loads(dumps(gpsd_json.sky_object(Sky("d", None, sats, Dops(hdop=0.95))) or {}))
    assert (sky["nSat"], sky["uSat"], sky["hdop"]) == (2, 1, 0.95)
    assert sky["satellites"] == [
        {"PRN": 5, "gnssid": 0, "svid": 5, "az": 60.0, "el": 34.0, "ss": 48.0, "used": True},
        {"PRN": 7, "gnssid": 0, "svid": 7, "el": 0.0, "used": False},  # az out of range
    ]


@pytest.mark.parametrize(
    ("talker", "prn", "expected"),
    [
        # gpsd's numbering: PRN = svid + 0 (GPS), -87 (SBAS), 64 (GLONASS), 300 (Galileo),
        # 400 (BeiDou), 192 (QZSS); SBAS given as 120-158 keeps that number.
        ("GP", 12, (12, 0, 12)),
        ("GP", 46, (46, 1, 133)),
        ("GN", 124, (124, 1, 124)),
        ("GP", 70, (70, 6, 6)),
        ("GL", 70, (70, 6, 6)),
        ("GL", 6, (70, 6, 6)),
        ("GA", 11, (311, 2, 11)),
        ("GB", 7, (407, 3, 7)),
        ("BD", 207, (407, 3, 7)),
        ("GQ", 2, (194, 5, 2)),
        ("GP", 195, (195, 5, 3)),
        ("GP", 0, (0, None, None)),
        ("GP", 999, (999, None, None)),
    ],
)
def test_satellite_numbering_follows_gpsd(
    talker: str, prn: int, expected: tuple[int, int | None, int | None]
) -> None:
    sat = gpsd_json.satellite_object(Satellite(talker, prn))
    assert (sat["PRN"], sat["gnssid"], sat["svid"]) == expected


def test_satellite_numbering_agrees_with_gpsd_on_the_nmea_logs(gpsd_testdata: Path) -> None:
    # Through the drivers' decoder; every satellite we name by a PRN gpsd also reports must
    # carry gpsd's gnssid/svid (the sets differ where the decoders see different sentences).
    decoder_mod = pytest.importorskip("markovgps.drivers.decoder")
    log_mod = pytest.importorskip("markovgps.drivers.gpsd_log")
    compared = 0
    for log_path in sorted((gpsd_testdata / "nmea").glob("*.log")):
        theirs: dict[int, tuple[object, object]] = {}
        for line in log_path.with_suffix(".log.chk").read_text(errors="replace").splitlines():
            if line.startswith('{"class":"SKY"'):
                for sat in json.loads(line).get("satellites", []):
                    theirs[sat["PRN"]] = (sat.get("gnssid"), sat.get("svid"))
        log = log_mod.parse_gpsd_log(log_path.read_bytes())
        decoder = decoder_mod.StreamDecoder(str(log_path), log.date_hint)
        for report in [*decoder.feed(log.body, None), *decoder.flush()]:
            obj = gpsd_json.sky_object(report) if isinstance(report, Sky) else None
            for sat in (obj or {}).get("satellites", []):  # type: ignore[attr-defined]
                if sat["PRN"] in theirs:
                    assert (sat.get("gnssid"), sat.get("svid")) == theirs[sat["PRN"]], log_path
                    compared += 1
    assert compared > 1000


def test_device_object_has_the_members_strict_clients_need() -> None:
    text = dumps(gpsd_json.device_object("/dev/ttyUSB0", driver="Trimble TSIP", activated_s=1.0e9,
                                         native=1, bps=9600, parity="O", cycle_s=1.0))  # fmt: skip
    assert text == (
        '{"class":"DEVICE","path":"/dev/ttyUSB0","driver":"Trimble TSIP","subtype":"",'
        '"activated":"2001-09-09T01:46:40.000Z","flags":1,"native":1,"bps":9600,"parity":"O",'
        '"stopbits":1,"cycle":1.00,"mincycle":1.00}'
    )
    lost = dumps(gpsd_json.device_object("/dev/pts/3", deactivated=True))
    assert lost == '{"class":"DEVICE","path":"/dev/pts/3","activated":0}'


def test_watch_version_error_objects() -> None:
    watch = gpsd_json.watch_object(enable=True, json=True, nmea=False, raw=0)
    assert dumps(watch) == (
        '{"class":"WATCH","enable":true,"json":true,"nmea":false,"raw":0,'
        '"scaled":false,"timing":false,"split24":false,"pps":false}'
    )
    version = gpsd_json.version_object()
    assert (version["proto_major"], version["proto_minor"]) == (3, 15)
    assert dumps(gpsd_json.error_object("x")) == '{"class":"ERROR","message":"x"}'


def test_markovgps_extension_object() -> None:
    raw = Epoch(device="d", time_s=1.0e9, mode=FixMode.FIX_3D, lat_deg=1.0, lon_deg=2.0,
                alt_hae_m=3.0)  # fmt: skip
    report = gpsd_json.FilterReport(error_enu_m=(0.1, -0.2, 0.3), sigma_enu_m=(1.0, 1.0, 2.0),
                                    innovation_enu_m=(0.5, 0.5, 0.5), nis=1.25, gated=False,
                                    gated_epochs=2, epochs=100)  # fmt: skip
    text = dumps(gpsd_json.markovgps_object(report, raw=raw))
    assert text == (
        '{"class":"MARKOVGPS","device":"d","time":"2001-09-09T01:46:40.000Z","mode":3,'
        '"rawLat":1.000000000,"rawLon":2.000000000,"rawAlt":3.0000,"errE":0.100,"errN":-0.200,'
        '"errU":0.300,"sigE":1.000,"sigN":1.000,"sigU":2.000,"innovE":0.500,"innovN":0.500,'
        '"innovU":0.500,"nis":1.250,"gated":false,"nGated":2,"nEpochs":100}'
    )
