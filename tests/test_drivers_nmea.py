"""The lean NMEA parser against pynmeagps, the reference, on every sentence of the test logs.

Every sentence our framer accepts from the gpsd logs is parsed by both; for the sentence types
we decode, each field we use must agree. A sentence pynmeagps rejects must be rejected by us
too; one we reject must be in ``DELIBERATE`` with the reason.
"""

from __future__ import annotations

import datetime
from pathlib import Path

import pytest
from pynmeagps import VALCKSUM, NMEAReader

from markovgps.drivers import nmea
from markovgps.drivers.decoder import StreamDecoder
from markovgps.drivers.epoch import Epoch, FixStatus
from markovgps.drivers.framing import Framer
from markovgps.drivers.gpsd_log import read_gpsd_log

# Sentences both parsers see differently on purpose: substring of the sentence -> reason.
# None in the current logs; the known cases (a malformed time or angle, which pynmeagps keeps
# as "" and we reject) are shown by test_we_reject_what_pynmeagps_keeps_as_empty.
DELIBERATE: dict[bytes, str] = {}


def _sentences(root: Path) -> list[tuple[str, bytes, bytes]]:
    out = []
    for path in sorted(root.glob("*/*.log")):
        framer = Framer()
        body = read_gpsd_log(path).body
        for frame in framer.feed(body) + framer.flush():
            if frame.protocol == "nmea":
                out.append((path.name, frame.raw, frame.payload))
    return out


def _get(msg: object, name: str) -> object:
    value = getattr(msg, name, "")
    return None if value == "" else value


def _tod_ms(value: object) -> int | None:
    if value is None:
        return None
    assert isinstance(value, datetime.time), value
    return ((value.hour * 60 + value.minute) * 60 + value.second) * 1000 + round(
        value.microsecond / 1000
    )


def _dop(value: object) -> float | None:
    return None if value is None or float(str(value)) >= nmea.DOP_INVALID else float(str(value))


def _knots(value: object) -> float | None:
    return None if value is None else float(str(value)) * nmea.KNOT_MPS


def _same(ours: object, ref: object) -> bool:
    if isinstance(ours, float) or isinstance(ref, float):
        if ours is None or ref is None:
            return False
        return abs(float(str(ours)) - float(str(ref))) <= 1e-9 * max(1.0, abs(float(str(ref))))
    return ours == ref


def _expected(record: object, ref: object) -> dict[str, tuple[object, object]]:
    """field -> (ours, pynmeagps's) for the fields the hot path uses."""
    g = _get
    pairs: dict[str, tuple[object, object]] = {}
    if isinstance(record, nmea.NmeaPosition):
        pairs["lat"] = (record.lat_deg, g(ref, "lat"))
        pairs["lon"] = (record.lon_deg, g(ref, "lon"))
        kind = record.sentence
        if kind == "GGK":
            return pairs
        pairs["time"] = (record.tod_ms, _tod_ms(g(ref, "time")))
        if kind in ("GGA", "GNS"):
            pairs["alt"] = (record.alt_msl_m, g(ref, "alt"))
            pairs["sep"] = (record.geoid_sep_m, g(ref, "sep"))
            pairs["numSV"] = (record.satellites_used, g(ref, "numSV"))
            pairs["HDOP"] = (record.hdop, _dop(g(ref, "HDOP")))
        if kind == "GGA":
            quality = g(ref, "quality")
            pairs["quality"] = (record.valid, quality is not None and int(str(quality)) > 0)
        if kind == "RMC":
            pairs["spd"] = (record.speed_mps, _knots(g(ref, "spd")))
            pairs["cog"] = (record.track_deg, g(ref, "cog"))
            pairs["status"] = (record.valid, g(ref, "status") in ("A", "D"))
            day = g(ref, "date")
            theirs = None
            if isinstance(day, datetime.date):
                theirs = (day.year % 100, day.month, day.day)
            pairs["date"] = (record.date, theirs)
            magvar, direction = g(ref, "mv"), g(ref, "mvEW")
            if magvar in ("", None) or abs(float(str(magvar))) <= nmea.MAGVAR_UNKNOWN_DEG:
                expected = None
            else:
                sign = {"E": 1.0, "W": -1.0}.get(str(direction))
                expected = None if sign is None else sign * float(str(magvar))
            pairs["mv"] = (record.magvar_deg, expected)
        if kind == "GNS":
            mode = str(g(ref, "posMode") or "")[:1]
            safe = g(ref, "navStatus") not in ("U", "V")
            pairs["posMode"] = (record.valid, mode not in ("", "N") and safe)
        if kind == "GLL":
            mode = g(ref, "posMode")
            pairs["status"] = (record.valid, g(ref, "status") == "A" and mode != "N")
    elif isinstance(record, nmea.NmeaGsa):
        pairs["navMode"] = (record.nav_mode, g(ref, "navMode"))
        pairs["PDOP"] = (record.pdop, _dop(g(ref, "PDOP")))
        pairs["HDOP"] = (record.hdop, _dop(g(ref, "HDOP")))
        pairs["VDOP"] = (record.vdop, _dop(g(ref, "VDOP")))
        svids = (g(ref, f"svid_{i:02d}") for i in range(1, 13))
        prns = tuple(int(str(s)) for s in svids if s is not None and int(str(s)) > 0)
        pairs["svids"] = (record.prns[:12], prns)
    elif isinstance(record, nmea.NmeaGsv):
        pairs["numMsg"] = (record.msg_count, g(ref, "numMsg"))
        pairs["msgNum"] = (record.msg_num, g(ref, "msgNum"))
        pairs["numSV"] = (record.in_view, g(ref, "numSV"))
        theirs_sats = []
        for i in range(1, 5):
            prn = g(ref, f"svid_{i:02d}")
            if prn is not None and int(str(prn)) > 0:
                theirs_sats.append(
                    (
                        int(str(prn)),
                        g(ref, f"elv_{i:02d}"),
                        g(ref, f"az_{i:02d}"),
                        g(ref, f"cno_{i:02d}"),
                    )
                )
        ours_sats = [(s.prn, s.elevation_deg, s.azimuth_deg, s.snr_dbhz) for s in record.satellites]
        pairs["satellites"] = (ours_sats, theirs_sats)
    elif isinstance(record, nmea.NmeaGst):
        pairs["time"] = (record.tod_ms, _tod_ms(g(ref, "time")))
        for ours_name, ref_name in (
            ("rms_m", "rangeRms"),
            ("major_m", "stdMajor"),
            ("minor_m", "stdMinor"),
            ("orient_deg", "orient"),
            ("lat_m", "stdLat"),
            ("lon_m", "stdLong"),
            ("alt_m", "stdAlt"),
        ):
            pairs[ref_name] = (getattr(record, ours_name), g(ref, ref_name))
    elif isinstance(record, nmea.NmeaZda):
        pairs["time"] = (record.tod_ms, _tod_ms(g(ref, "time")))
        parts = (g(ref, "year"), g(ref, "month"), g(ref, "day"))
        pairs["date"] = (record.date, None if None in parts else parts)
    elif isinstance(record, nmea.NmeaVtg):
        pairs["cogt"] = (record.track_deg, g(ref, "cogt"))
        pairs["sogn"] = (record.speed_mps, _knots(g(ref, "sogn")))
    return pairs


def _differences(ours: object, ref: object) -> list[str]:
    out = []
    for name, (mine, theirs) in _expected(ours, ref).items():
        if isinstance(mine, list | tuple) and isinstance(theirs, list | tuple):
            same = len(mine) == len(theirs) and all(
                all(_same(a, b) for a, b in zip(x, y, strict=True))
                if isinstance(x, tuple) and isinstance(y, tuple)
                else _same(x, y)
                for x, y in zip(mine, theirs, strict=True)
            )
        else:
            same = _same(mine, theirs) if mine is not None or theirs is not None else True
        if not same:
            out.append(f"{name}: ours {mine!r}, pynmeagps {theirs!r}")
    return out


def test_every_sentence_agrees_with_pynmeagps(gpsd_testdata: Path) -> None:
    sentences = _sentences(gpsd_testdata)
    assert len(sentences) > 10_000
    decoded: dict[str, int] = {}
    problems = []
    for log, raw, payload in sentences:
        try:
            ref = NMEAReader.parse(raw, validate=VALCKSUM)
            ref_error = None
        except Exception as exc:  # pynmeagps raises several unrelated exception types
            ref, ref_error = None, exc
        try:
            ours = nmea.parse_sentence(payload)
            our_error: Exception | None = None
        except nmea.NmeaFieldError as exc:
            ours, our_error = None, exc
        deliberate = next((why for key, why in DELIBERATE.items() if key in raw), None)
        if ref_error is not None:
            if ours is not None and deliberate is None:
                problems.append(f"{log}: {raw!r}: pynmeagps rejects ({ref_error}), we accept")
            continue
        if our_error is not None:
            if deliberate is None:
                problems.append(f"{log}: {raw!r}: we reject ({our_error}), pynmeagps accepts")
            continue
        if ours is None:
            continue
        name = type(ours).__name__
        decoded[name] = decoded.get(name, 0) + 1
        problems.extend(f"{log}: {raw!r}: {d}" for d in _differences(ours, ref))
    print(f"\nsentences compared: {sum(decoded.values())} {decoded}")
    assert not problems, "\n".join(problems[:40])
    assert {"NmeaPosition", "NmeaGsa", "NmeaGsv", "NmeaGst", "NmeaZda", "NmeaVtg"} <= set(decoded)


def _sentence(body: str) -> bytes:
    checksum = 0
    for byte in body.encode():
        checksum ^= byte
    return f"${body}*{checksum:02X}\r\n".encode()


TRIMBLE = [
    "PTNL,GGK,102939.00,051910,5000.97323841,N,00827.62010742,E,5,09,1.9,EHT150.790,M",
    "PTNL,GGK,172814.00,071296,3723.46587704,N,12202.26957864,W,3,06,1.7,EHT-6.777,M",
    "PTNL,PJK,202831.50,011112,+805083.350,N,+388997.346,E,10,09,1.5,GHT+25.478,M",
]


@pytest.mark.parametrize("body", TRIMBLE)
def test_trimble_proprietary_sentences_agree_with_pynmeagps(body: str) -> None:
    raw = _sentence(body)
    ref = NMEAReader.parse(raw, validate=VALCKSUM)
    ours = nmea.parse_sentence(raw[1:].split(b"*")[0])
    if isinstance(ours, nmea.NmeaPosition):
        assert ours.sentence == "GGK"
        assert _same(ours.lat_deg, ref.lat) and _same(ours.lon_deg, ref.lon)
        assert ours.satellites_used == ref.sip
        height = str(ref.height)
        assert ours.alt_hae_m == pytest.approx(float(height[3:]))
        utc = ref.utctime
        assert ours.tod_ms == ((utc.hour * 60 + utc.minute) * 60 + utc.second) * 1000
        assert ours.valid == (int(ref.gpsQual) > 0)
    else:
        assert isinstance(ours, nmea.NmeaGrid)
        assert ours.northing_m == pytest.approx(float(ref.northing))
        assert ours.easting_m == pytest.approx(float(ref.easting))
        assert ours.height_m == pytest.approx(float(str(ref.height)[3:]))


def test_ggk_quality_maps_rtk_fixed_and_float() -> None:
    fixed = nmea.parse_sentence(_sentence(TRIMBLE[1])[1:].split(b"*")[0])
    assert isinstance(fixed, nmea.NmeaPosition)
    assert fixed.status == FixStatus.RTK_FIXED
    assert fixed.date == (96, 7, 12)  # GGK dates are mmddyy


BROKEN = [
    "GPGGA,1235x9,4807.038,N,01131.324,E,1,08,0.9,545.4,M,46.9,M,,",  # bad time
    "GPGGA,123519,48x7.038,N,01131.324,E,1,08,0.9,545.4,M,46.9,M,,",  # bad latitude
    "GPGGA,123519,4807.038,Q,01131.324,E,1,08,0.9,545.4,M,46.9,M,,",  # bad hemisphere
    "GPGGA,123519,4807.038,N,01131.324,E,1,08,0.9,5a45.4,M,46.9,M,,",  # bad altitude
    "GPRMC,225446,A,4916.45,N,12311.12,W,000.5,054.7,321394,020.3,E",  # bad date
    "GPGSV,2,1,08,01,40,083",  # wrong field count
    "GPZDA,201530.00,04,13,2003,,",  # month 13
]


@pytest.mark.parametrize("body", BROKEN)
def test_broken_sentences_are_rejected(body: str) -> None:
    with pytest.raises(nmea.NmeaFieldError):
        nmea.parse_sentence(body.encode())


def test_broken_sentences_are_counted_and_skipped_by_the_decoder() -> None:
    decoder = StreamDecoder("test")
    good = "GPGGA,123519,4807.038,N,01131.324,E,1,08,0.9,545.4,M,46.9,M,,"
    stream = b"".join(_sentence(body) for body in BROKEN) + _sentence(good)
    stream += b"$GPGGA,123520,4807.038,N*00\r\n"  # bad checksum
    reports = decoder.feed(stream) + decoder.flush()
    counters = decoder.counters
    assert counters.unparsed == len(BROKEN)
    assert counters.bad_checksums == 1
    assert len(reports) == 1


def test_sentences_pynmeagps_rejects_are_rejected_too() -> None:
    # A non-numeric float field makes pynmeagps raise: we must not accept the sentence.
    raw = _sentence(BROKEN[3])
    with pytest.raises(Exception, match="alt"):
        NMEAReader.parse(raw, validate=VALCKSUM)
    with pytest.raises(nmea.NmeaFieldError):
        nmea.parse_sentence(raw[1:].split(b"*")[0])


@pytest.mark.parametrize(("body", "field"), [(BROKEN[0], "time"), (BROKEN[1], "lat")])
def test_we_reject_what_pynmeagps_keeps_as_empty(body: str, field: str) -> None:
    # Deliberate difference: a corrupted time tag or latitude would put a wrong value into
    # an epoch, so the whole sentence is rejected; pynmeagps keeps it with the field "".
    assert getattr(NMEAReader.parse(_sentence(body), validate=VALCKSUM), field) == ""
    with pytest.raises(nmea.NmeaFieldError):
        nmea.parse_sentence(body.encode())


def test_garmin_altitude_in_feet_makes_a_3d_fix() -> None:
    # gpsd's processPGRMZ: altitude in feet ("f"), taken as MSL, and the fix dimension
    record = nmea.parse_sentence(b"PGRMZ,246,f,3")
    assert record == nmea.NmeaAltitude(246 * 0.3048, 3)
    assert nmea.parse_sentence(b"PGRMZ,,f,1") == nmea.NmeaAltitude(None, 1)
    rmc = "GPRMC,225310,A,4527.458,S,16709.165,E,000.0,094.5,060601,024.1,W"
    decoder = StreamDecoder("garmin", datetime.date(2001, 6, 6))
    cycles = (_sentence(rmc) + _sentence("PGRMZ,48,f,3")) * 2
    epochs = [r for r in decoder.feed(cycles) + decoder.flush() if isinstance(r, Epoch)]
    epoch = epochs[0]
    assert int(epoch.mode) == 3
    assert epoch.alt_msl_m == pytest.approx(48 * 0.3048)
    assert epoch.magvar_deg == pytest.approx(-24.1)
    # a GGA's altitude (decimetres) is kept over PGRMZ's whole feet
    gga = "GPGGA,225310,4527.458,S,16709.165,E,1,05,2.1,14.6,M,1.1,M,,"
    decoder = StreamDecoder("garmin", datetime.date(2001, 6, 6))
    cycles = (_sentence(gga) + _sentence("PGRMZ,48,f,3")) * 2
    epochs = [r for r in decoder.feed(cycles) + decoder.flush() if isinstance(r, Epoch)]
    assert epochs[0].alt_msl_m == pytest.approx(14.6)
