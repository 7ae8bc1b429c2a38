"""The RINEX reader and RINEX sessions.

Independent references: RTKLIB's ``convbin`` (Debian rtklib 2.4.3) reads the real files and
writes them again in the other RINEX version (2.10 -> 3.04, 3.04 -> 2.11): the values our
reader gets from the original must equal what it gets from convbin's rewrite, in the other
layout (continuation lines, other codes), to the printed precision (3 decimals for
observations, 12 significant digits for ephemerides). Values quoted from the files' text
(checked by eye) pin the field mapping; synthetic files with known values cover the cases
the real files lack (event flags, blank values, malformed lines, time systems, gzip without
the name, Hatanaka, not RINEX).
"""

from __future__ import annotations

import gzip
import itertools
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import StepClock, require_program, testdata

from markovgps.core.errors import DeviceError, EndOfSourceError, ProtocolError, UriError
from markovgps.drivers.rinex.nav import read_nav
from markovgps.drivers.rinex.obs import ObsReader, RawObsEpoch
from markovgps.drivers.rinex.session import RinexSource, find_nav_file, open_rinex_session
from markovgps.drivers.rinex.text import gps_week_tow
from markovgps.drivers.sources import open_source, parse
from markovgps.drivers.sources.replay import ReplaySource
from markovgps.drivers.sources.uri import ReplaySettings

OBS_HALF_UNIT = 0.0005 + 1e-9  # F14.3 printed values, plus float slack
NAV_REL = 5e-12  # 12 digits after the point of a D19.12 mantissa (RTKLIB prints .dddd or d.ddd)


def real_file(folder: str, name: str) -> Path:
    """``real/<folder>/<name>`` of the shared test data; skips the test when missing."""
    return testdata("real", folder, name)


def raw(path: Path) -> list[RawObsEpoch]:
    with ObsReader(path) as reader:
        return list(reader.raw_epochs())


def convbin(tmp_path: Path, src: Path, version: str, name: str) -> Path:
    out = tmp_path / name
    subprocess.run(
        [require_program("convbin"), "-r", "rinex", "-v", version, "-od", "-os", "-o", str(out),
         str(src)],
        check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    return out


def close(a: float, b: float, rel: float) -> bool:
    return a == b or math.isclose(a, b, rel_tol=rel, abs_tol=0.0)


# -- the real files against convbin ----------------------------------------------------------


def test_rinex2_obs_matches_convbins_rinex3_rewrite(tmp_path: Path) -> None:
    src = real_file("geonet-rinex", "07590920.05o")
    ours = raw(src)
    theirs = raw(convbin(tmp_path, src, "3.04", "out.obs"))
    assert len(ours) == len(theirs) == 120
    pairs = {"C1": "C1C", "L1": "L1C", "P2": "C2W", "L2": "L2W"}
    compared = 0
    for mine, ref in zip(ours, theirs, strict=True):
        assert (mine.gps_week, mine.tow_s) == (ref.gps_week, pytest.approx(ref.tow_s, abs=1e-7))
        assert set(mine.satellites) == set(ref.satellites)
        for sat, values in mine.satellites.items():
            assert {pairs[code] for code in values} == set(ref.satellites[sat])
            for v2, value in values.items():
                assert abs(value.value - ref.satellites[sat][pairs[v2]].value) <= OBS_HALF_UNIT
                compared += 1
    assert compared > 3 * 948


def test_rinex3_gz_obs_matches_convbins_rinex2_rewrite(tmp_path: Path) -> None:
    src = real_file("nagoya-static-rinex", "rover.obs.gz")
    plain = tmp_path / "rover.obs"  # convbin would gunzip beside the (read-only) original
    with gzip.open(src, "rb") as f_in, plain.open("wb") as f_out:
        shutil.copyfileobj(f_in, f_out)
    with ObsReader(src) as reader:
        ours = list(reader.epochs())
        counts = reader.counts
    with ObsReader(convbin(tmp_path, plain, "2.11", "out.obs")) as reader:
        assert reader.header.version == 2.11
        theirs = list(reader.epochs())
    assert len(ours) == len(theirs) == 301
    assert counts.gps_records == sum(len(e.satellites) for e in theirs) == 3504
    assert counts.other_systems == {"C": 7826, "E": 2462, "J": 903, "R": 2408}
    for mine, ref in zip(ours, theirs, strict=True):
        assert (mine.gps_week, mine.receive_tow_s) == (ref.gps_week, ref.receive_tow_s)
        for a, b in zip(mine.satellites, ref.satellites, strict=True):
            assert a.prn == b.prn
            for name in ("c1_m", "p2_m", "d1_hz", "snr1_dbhz"):
                x, y = getattr(a, name), getattr(b, name)
                assert (x is None) == (y is None), (a, b, name)
                assert x is None or y is None or abs(x - y) <= OBS_HALF_UNIT, (a, b, name)
    assert sum(s.d1_hz is not None for e in ours for s in e.satellites) > 3000


def test_rinex3_mixed_nav_matches_convbins_rinex2_rewrite(tmp_path: Path) -> None:
    src = real_file("nagoya-static-rinex", "base.nav")
    ours = read_nav(src)
    out = tmp_path / "out.nav"
    subprocess.run(
        [require_program("convbin"), "-r", "rinex", "-v", "2.11", "-n", str(out), str(src)],
        check=True, capture_output=True, timeout=60,
    )  # fmt: skip
    theirs = read_nav(out)
    assert len(ours.ephemerides) == len(theirs.ephemerides) == 13
    assert ours.skipped == {"R": 19, "E": 67, "C": 32, "J": 3}
    assert theirs.skipped == {}
    by_key = {(e.prn, e.iode): e for e in theirs.ephemerides}
    for mine in ours.ephemerides:
        ref = by_key[(mine.prn, mine.iode)]
        for field in mine.__dataclass_fields__:
            a, b = getattr(mine, field), getattr(ref, field)
            assert close(float(a), float(b), NAV_REL), (mine.prn, field, a, b)


# -- values quoted from the files' text ------------------------------------------------------


def test_rinex2_obs_values_as_printed() -> None:
    with ObsReader(real_file("geonet-rinex", "07590920.05o")) as reader:
        header = reader.header
        epochs = list(reader.epochs())
        counts = reader.counts
    assert header.version == 2.10 and header.obs_types["G"] == ("L1", "C1", "L2", "P2")
    assert header.approx_position_ecef_m == (-3976219.5082, 3382372.5671, 3652512.9849)
    assert header.interval_s == 30.0 and header.time_system == "GPS"
    # " 05  4  2  0  0  0.0000000  0  8G 3G 7G 8G11G19G20G24G28": 2005-04-02 is a Saturday
    # of GPS week 1316, so the time of week is 6 days
    first = epochs[0]
    assert (first.gps_week, first.receive_tow_s) == (1316, 6 * 86400.0)
    assert [s.prn for s in first.satellites] == [3, 7, 8, 11, 19, 20, 24, 28]
    # "  55923622.160    24767686.375    43647388.2424   24767684.8224" (L1 C1 L2 P2)
    g03 = first.satellites[0]
    assert (g03.c1_m, g03.p1_m, g03.p2_m, g03.d1_hz) == (24767686.375, None, 24767684.822, None)
    # the epoch " 05  4  2  0 48  0.0040000" follows an event (flag 4, one COMMENT record)
    late = next(e for e in epochs if abs(e.receive_tow_s - (6 * 86400 + 48 * 60 + 0.004)) < 1e-9)
    assert late.satellites[0].prn == 1 and late.satellites[0].c1_m == 25881667.680
    assert counts.epochs == 120 and counts.event_records == 3 and counts.malformed_lines == 0
    with ObsReader(real_file("geonet-rinex", "07590920.05o")) as reader:
        (lli_epoch,) = [e for _, e in zip(range(1), reader.raw_epochs(), strict=False)]
    assert lli_epoch.satellites["G03"]["L2"].lli == 4  # "43647388.2424": LLI 4, no SSI
    assert lli_epoch.satellites["G03"]["L2"].ssi is None


def test_rinex3_obs_values_as_printed() -> None:
    with ObsReader(real_file("nagoya-static-rinex", "rover.obs.gz")) as reader:
        assert reader.header.version == 3.04
        assert reader.header.obs_types["G"][:5] == ("X1", "C1C", "L1C", "D1C", "S1C")
        first = next(reader.epochs())
    # "> 2024 06 24 08 20  0.0000000  0 57": Monday of GPS week 2320, 08:20
    assert (first.gps_week, first.receive_tow_s) == (2320, 86400.0 + 8 * 3600 + 20 * 60)
    g05 = first.satellites[0]
    # G05 ... C1C 20590792.555, D1C -105.331, S1C 46.938, C2W 20590787.352 (from the text)
    assert (g05.prn, g05.c1_m, g05.d1_hz, g05.snr1_dbhz, g05.p2_m) == (
        5, 20590792.555, -105.331, 46.938, 20590787.352
    )  # fmt: skip


def test_rinex2_nav_values_as_printed() -> None:
    nav = read_nav(real_file("geonet-rinex", "07590920.05n"))
    # 162 records (lines starting "PRN yy"), 28 PRNs; no other system in a RINEX 2 GPS file
    assert len(nav.ephemerides) == 162 and nav.skipped == {} and nav.malformed_records == 0
    assert len({e.prn for e in nav.ephemerides}) == 28
    # the first record: " 1 05  4  2  2  0  0.0 3.966595977540D-04 1.705302565820D-12 ..."
    eph = nav.ephemerides[0]
    assert (eph.prn, eph.af0_s, eph.af1_s_per_s, eph.af2_s_per_s2) == (
        1, 3.966595977540e-04, 1.705302565820e-12, 0.0
    )  # fmt: skip
    assert (eph.iode, eph.crs_m, eph.m0_rad) == (140, -52.1875, 2.871534990340)
    assert (eph.sqrt_a_sqrt_m, eph.toe_s, eph.week, eph.iodc) == (5153.636478420, 525600, 1316, 396)
    assert eph.toc_s == 6 * 86400 + 2 * 3600 and eph.tgd_s == -3.259629011150e-09
    assert (eph.tow_s, eph.health, eph.ura_index, eph.l2_codes) == (519576, 0, 0, 1)
    assert eph.omega_dot_rad_per_s == -7.889971342930e-09 and eph.i0_rad == 9.833919144490e-01
    ion = nav.ion_utc
    assert ion is not None and nav.leap_seconds == 13
    assert ion.alpha == (1.1180e-08, 1.4900e-08, -5.9600e-08, -5.9600e-08)
    assert ion.beta == (8.8060e04, 1.6380e04, -1.9660e05, -1.3110e05)
    assert (ion.a0_s, ion.a1_s_per_s, ion.tot_s) == (-2.793967723850e-09, -5.329070518200e-15,
                                                      61440.0)  # fmt: skip
    assert ion.wn_t == 1061 % 256 and ion.delta_t_ls_s == 13.0


def test_rinex3_nav_header_as_printed() -> None:
    nav = read_nav(real_file("nagoya-static-rinex", "base.nav"))
    ion = nav.ion_utc
    assert ion is not None and nav.leap_seconds == 18
    assert ion.alpha == (1.8626e-08, 2.2352e-08, -1.1921e-07, -5.9605e-08)
    assert ion.beta == (1.2902e05, 1.6384e05, -1.9661e05, -2.6214e05)
    # "GPUT -9.3132257462E-10-7.993605777E-15 319488 2320"
    assert (ion.a0_s, ion.a1_s_per_s, ion.tot_s, ion.wn_t) == (
        -9.3132257462e-10, -7.993605777e-15, 319488.0, 2320 % 256
    )  # fmt: skip
    g05 = next(e for e in nav.ephemerides if e.prn == 5)
    # "G05 2024 06 24 10 00 00-1.774230040610E-04": toc Monday 10:00 of week 2320
    assert (g05.toc_s, g05.af0_s, g05.week, g05.iode, g05.tow_s) == (
        86400 + 36000, -1.774230040610e-04, 2320, 72, 115218
    )  # fmt: skip


# -- synthetic files: what the real ones lack ------------------------------------------------


def _v3_line(sat: str, values: list[float | None], lli: str = " ", ssi: str = " ") -> str:
    fields = "".join(
        " " * 16 if v is None else f"{v:14.3f}{lli}{ssi}" for v in values
    )  # fmt: skip
    return f"{sat}{fields}".rstrip()


def _v3_header(types: str = "C1C L1C D1C S1C C2W", system: str = "GPS") -> list[str]:
    codes = types.split()
    return [
        f"{'3.04':>9}{'':11}{'OBSERVATION DATA':20}{'M':20}RINEX VERSION / TYPE",
        f"{f'G{len(codes):5d} ' + ' '.join(codes):60}SYS / # / OBS TYPES",
        f"{'R    2 C1C L1C':60}SYS / # / OBS TYPES",
        f"{2024:6d}{1:6d}{7:6d}{0:6d}{0:6d}{0.0:13.7f}{'':5}{system:3}{'':9}TIME OF FIRST OBS",
        f"{'':60}END OF HEADER",
    ]


def _write(path: Path, lines: list[str], compress: bool = False) -> Path:
    data = ("\n".join(lines) + "\n").encode("ascii")
    path.write_bytes(gzip.compress(data) if compress else data)
    return path


def test_rinex3_blank_zero_missing_and_malformed(tmp_path: Path) -> None:
    lines = [
        *_v3_header(),
        "> 2024 01 07 00 00  0.0000000  0  3",
        _v3_line("G05", [20e6, 105e6, -100.5, 45.25, 20e6 + 2.5], lli="1", ssi="7"),
        _v3_line("G12", [21e6, None, 0.0, None, None]),  # blank and 0.0: not observed
        _v3_line("R03", [19e6, 100e6]),
        "garbage that is not an epoch",
        "> 2024 01 07 00 00  1.0000000  0  3",  # says 3 satellites, has 1
        _v3_line("G05", [20e6 + 1, 105e6, -100.5, 45.25, 20e6 + 3.5]),
        "> 2024 01 07 00 00  2.0000000  0  2",
        "G07  not-a-number    105000000.000",
        _v3_line("G09", [22e6, 1e8, 1.0, 40.0, 22e6 + 1.0]),
        "> 2024 01 07 00 00  3.0000000  4  1",  # header records follow
        f"{'a comment':60}COMMENT",
        "> 2024 01 07 00 00  4.0000000  6  1",  # cycle-slip records: skipped
        _v3_line("G05", [20e6, 105e6]),
        "> 2024 01 07 00 00  5.0000000  1  1",  # power failure before: still an epoch
        _v3_line("G05", [20e6 + 5, None, None, None, None]),
    ]
    # plain and gzip without the .gz name: the same content
    for path in (_write(tmp_path / "a.24o", lines), _write(tmp_path / "b.24o", lines, True)):
        with ObsReader(path) as reader:
            epochs = list(reader.epochs())
            counts = reader.counts
        assert [e.receive_tow_s for e in epochs] == [0.0, 1.0, 2.0, 5.0]
        assert all(e.gps_week == 2296 for e in epochs)  # 2024-01-07 is a Sunday, week 2296
        g05, g12 = epochs[0].satellites
        assert (g05.prn, g05.c1_m, g05.p1_m, g05.p2_m, g05.d1_hz, g05.snr1_dbhz) == (
            5, 20e6, None, 20e6 + 2.5, -100.5, 45.25
        )  # fmt: skip
        assert (g12.prn, g12.c1_m, g12.d1_hz, g12.snr1_dbhz, g12.p2_m) == (
            12,
            21e6,
            None,
            None,
            None,
        )
        assert [s.prn for s in epochs[2].satellites] == [9]
        assert counts.other_systems == {"R": 1}
        assert counts.malformed_lines == 1  # the garbage line
        assert counts.malformed_records == 3  # two missing from the short epoch, one unparsable
        assert counts.event_records == 1 and counts.cycle_slip_epochs == 1
    with ObsReader(tmp_path / "a.24o") as reader:
        (first, *_rest) = list(reader.raw_epochs())
    assert first.satellites["G05"]["C1C"].lli == 1 and first.satellites["G05"]["C1C"].ssi == 7
    assert first.satellites["G12"]["D1C"].value == 0.0  # the raw view keeps what is printed
    assert first.satellites["R03"]["L1C"].value == 100e6


def _v2_lines() -> list[str]:
    """A RINEX 2.11 file: 14 satellites (a continuation line), 7 types (2 lines each)."""
    types = ("C1", "P1", "L1", "P2", "L2", "D1", "S1")
    prns = list(range(1, 15))
    lines = [
        f"{'2.11':>9}{'':11}{'OBSERVATION DATA':20}{'G':20}RINEX VERSION / TYPE",
        f"{len(types):6d}" + "".join(f"{t:>6}" for t in types).ljust(54) + "# / TYPES OF OBSERV",
        f"{'':60}END OF HEADER",
    ]
    sats = "".join(f"G{p:2d}" for p in prns)
    lines.append(f" 05  4  2  0  0  0.0000000  0{len(prns):3d}{sats[:36]}")
    lines.append(f"{'':32}{sats[36:]}")
    for p in prns:
        values = [20e6 + p, None, 1e8 + p, 20e6 + p + 2, 7.5e7, -1000.0 - p, 40.0 + p]
        text = "".join(" " * 16 if v is None else f"{v:14.3f}  " for v in values)
        lines += [text[:80].rstrip(), text[80:].rstrip()]
    # a new list of types (flag 4), then an epoch that uses it
    lines.append(f"{'':28}4  2")
    lines.append(f"{2:6d}{'C1':>6}{'D1':>6}".ljust(60) + "# / TYPES OF OBSERV")
    lines.append(f"{'changed types':60}COMMENT")
    lines.append(" 05  4  2  0  0 30.0000000  0  1G 3")
    lines.append(f"{21e6:14.3f}  {-5.5:14.3f}  ")
    return lines


def test_rinex2_continuations_and_changed_types(tmp_path: Path) -> None:
    path = _write(tmp_path / "site0920.05o", _v2_lines())
    with ObsReader(path) as reader:
        epochs = list(reader.epochs())
        counts = reader.counts
    assert len(epochs) == 2 and counts.malformed_lines == counts.malformed_records == 0
    first = epochs[0]
    assert [s.prn for s in first.satellites] == list(range(1, 15))
    s14 = first.satellites[13]
    assert (s14.c1_m, s14.p1_m, s14.p2_m, s14.d1_hz, s14.snr1_dbhz) == (
        20e6 + 14, None, 20e6 + 16, -1014.0, 54.0
    )  # fmt: skip
    (g03,) = epochs[1].satellites
    assert (g03.prn, g03.c1_m, g03.d1_hz, g03.p2_m) == (3, 21e6, -5.5, None)
    assert counts.event_records == 2


@pytest.mark.parametrize(
    ("system", "leap", "shift_s"),
    [("GPS", None, 0.0), ("GAL", None, 0.0), ("BDT", None, 14.0), ("GLO", 18, 18.0),
     ("GLO", None, 18.0)],
)  # fmt: skip
def test_time_systems(tmp_path: Path, system: str, leap: int | None, shift_s: float) -> None:
    lines = _v3_header(system=system)
    if leap is not None:
        lines.insert(-1, f"{leap:6d}{'':54}LEAP SECONDS")
    lines += ["> 2024 01 07 00 00 10.0000000  0  1", _v3_line("G05", [20e6])]
    with ObsReader(_write(tmp_path / "t.24o", lines)) as reader:
        (epoch,) = list(reader.epochs())
    assert (epoch.gps_week, epoch.receive_tow_s) == (2296, 10.0 + shift_s)  # table: 18 s in 2024


def test_not_rinex_hatanaka_and_wrong_type_are_clear_errors(tmp_path: Path) -> None:
    nmea = _write(tmp_path / "x.24o", ["$GPGGA,000000.00,,,,,0,00,,,M,,M,,*66"])
    with pytest.raises(ProtocolError, match="not a RINEX file"):
        ObsReader(nmea)
    crx = _write(
        tmp_path / "x.24d", [f"{'3.0':<20}{'COMPACT RINEX FORMAT':40}CRINEX VERS   / TYPE"]
    )
    with pytest.raises(ProtocolError, match="Hatanaka"):
        ObsReader(crx)
    nav = real_file("geonet-rinex", "07590920.05n")
    with pytest.raises(ProtocolError, match="not observation"):
        ObsReader(nav)
    with pytest.raises(ProtocolError, match="not navigation"):
        read_nav(real_file("geonet-rinex", "07590920.05o"))
    with pytest.raises(DeviceError, match="No such file"):
        ObsReader(tmp_path / "missing.24o")
    truncated = tmp_path / "cut.24o"
    data = gzip.compress(("\n".join(_v3_header()) + "\n").encode() + b"> 2024" * 2000)
    truncated.write_bytes(data[: len(data) - 40])
    with ObsReader(truncated) as reader:
        assert list(reader.epochs()) == []  # a warning, not a traceback


def test_nav_malformed_records_are_counted(tmp_path: Path) -> None:
    text = real_file("geonet-rinex", "07590920.05n").read_text().splitlines()
    body = text.index(next(line for line in text if "END OF HEADER" in line)) + 1
    broken = [*text[: body + 8], text[body + 8][:22] + "   not a number here", *text[body + 9 :]]
    broken = broken[: body + 29] + broken[body + 32 :]  # the 4th record cut short
    nav = read_nav(_write(tmp_path / "b.05n", broken))
    assert nav.malformed_records == 2
    assert len(nav.ephemerides) == 160


# -- sessions --------------------------------------------------------------------------------


def test_nav_file_found_beside_the_observations(tmp_path: Path) -> None:
    def touch(*names: str) -> None:
        for name in names:
            (tmp_path / name).write_text("")

    touch("site0920.05o", "site0920.05n", "site0920.05g")
    assert find_nav_file(tmp_path / "site0920.05o") == tmp_path / "site0920.05n"
    touch("ABCD00JPN_R_20240010000_01D_30S_MO.rnx.gz", "ABCD00JPN_R_20240010000_01D_MN.rnx.gz")
    found = find_nav_file(tmp_path / "ABCD00JPN_R_20240010000_01D_30S_MO.rnx.gz")
    assert found == tmp_path / "ABCD00JPN_R_20240010000_01D_MN.rnx.gz"
    other = tmp_path / "other"
    other.mkdir()
    (other / "rover.obs.gz").write_text("")
    assert find_nav_file(other / "rover.obs.gz") is None
    (other / "base.nav").write_text("")  # the only navigation file there
    assert find_nav_file(other / "rover.obs.gz") == other / "base.nav"
    (other / "more.nav").write_text("")  # two: no guess
    assert find_nav_file(other / "rover.obs.gz") is None
    with pytest.raises(DeviceError, match="no navigation file"):
        open_rinex_session(_write(other / "rover.obs.gz", _v3_header()))


def test_session_positions_near_the_marker() -> None:
    obs = real_file("geonet-rinex", "07590920.05o")
    session = open_rinex_session(obs)  # the .05n beside it
    fixes = list(session.fixes())
    assert session.nav_path.name == "07590920.05n"
    counts = session.counts
    assert counts.epochs == 120 and counts.fixes == len(fixes) and counts.fixes >= 100
    marker = session.reader.header.approx_position_ecef_m
    assert marker is not None
    errors = sorted(math.dist(f.solution.position_ecef_m, marker) for f in fixes)
    # single-point L1 code: a few metres; a wrong week, time system or field is km
    assert errors[len(errors) // 2] < 5.0
    times = [f.epoch.time_s for f in fixes]
    assert all(t is not None for t in times) and times == sorted(times)  # type: ignore[type-var]
    # 2005-04-02 00:00:00 GPS is 23:59:47 UTC of 04-01 (13 leap seconds)
    assert times[0] == pytest.approx(1112400000.0 - 13.0, abs=0.01)
    session.close()


RTKLIB_SPP = "pos1-navsys=1\npos1-elmask=15\npos1-ionoopt=brdc\npos1-tropopt=saas\n"


def _rnx2rtkp_ecef(tmp_path: Path, obs: Path, nav: Path) -> dict[float, tuple[float, ...]]:
    """rnx2rtkp -p 0 -e (GPS only, 15 deg, broadcast iono, Saastamoinen): GPST key -> ECEF."""
    conf = tmp_path / "spp.conf"
    conf.write_text(RTKLIB_SPP)
    pos = tmp_path / "out.pos"
    subprocess.run(
        [require_program("rnx2rtkp"), "-p", "0", "-e", "-k", str(conf), "-o", str(pos),
         str(obs), str(nav)],
        check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    out = {}
    for line in pos.read_text().splitlines():
        if line.startswith("%") or not line.strip():
            continue
        ymd, hms, x, y, z = line.split()[:5]
        yy, mo, dd = (int(v) for v in ymd.split("/"))
        hh, mi, ss = hms.split(":")
        week, tow = gps_week_tow(yy, mo, dd, int(hh), int(mi), float(ss))
        out[round(week * 604_800 + tow, 1)] = (float(x), float(y), float(z))
    return out


def test_session_fixes_match_rnx2rtkp(tmp_path: Path) -> None:
    """The whole chain (reader, navigation, positioner) against RTKLIB reading the same
    files, at issue 10's targets: median 3-D difference <= 0.3 m, 95th percentile <= 1 m,
    the same epochs solved within 2 %."""
    obs = real_file("geonet-rinex", "30400920.05o")
    nav = real_file("geonet-rinex", "30400920.05n")
    theirs = _rnx2rtkp_ecef(tmp_path, obs, nav)
    session = open_rinex_session(obs, nav)
    ours = {round(f.solution.gps_time_s, 1): f.solution.position_ecef_m for f in session.fixes()}
    session.close()
    assert len(theirs) > 100 and abs(len(ours) - len(theirs)) <= 0.02 * len(theirs)
    common = sorted(set(ours) & set(theirs))
    assert len(common) >= 0.98 * len(theirs)
    diffs = sorted(math.dist(ours[k], theirs[k]) for k in common)
    assert diffs[len(diffs) // 2] <= 0.3 and diffs[int(0.95 * (len(diffs) - 1))] <= 1.0


def test_replay_uri_gives_rinex_epochs() -> None:
    obs = real_file("nagoya-static-rinex", "rover.obs.gz")
    nav = real_file("nagoya-static-rinex", "base.nav")
    uri = parse(f"replay:{obs}?nav={nav}&speed=inf&loop=2")
    assert uri.settings.nav_path == str(nav)  # type: ignore[union-attr]
    source = open_source(uri)
    assert isinstance(source, RinexSource) and not source.live
    source.open()
    epochs = []
    with pytest.raises(EndOfSourceError):
        while True:
            epoch = source.read(1.0)
            if epoch is not None:
                epochs.append(epoch)
    assert len(epochs) == 2 * 301 and source.passes == 2
    assert epochs[0].protocol == "rinex-spp" and epochs[0].vel_enu_mps is not None
    # without nav=: detected by content, the only navigation file beside it is used
    assert isinstance(open_source(f"replay:{obs}"), RinexSource)
    assert isinstance(open_source(f"replay:{real_file('geonet-rinex', '07590920.05n')}"),
                      ReplaySource)  # fmt: skip
    with pytest.raises(UriError, match="nav"):
        parse(f"replay:{obs}?nav=")


def test_replay_is_paced_by_the_epoch_times() -> None:
    obs = real_file("geonet-rinex", "07590920.05o")
    clock = StepClock()
    source = RinexSource(ReplaySettings(str(obs), speed=10.0), clock=clock)
    source.open()
    times = []
    for _ in range(5):
        epoch = source.read(60.0)
        assert epoch is not None and epoch.time_s is not None
        times.append(epoch.time_s)
    source.close()
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert [round(w, 3) for w in clock.waits] == [round(g / 10.0, 3) for g in gaps]  # 30 s / 10
    assert all(abs(g - 30.0) < 0.01 for g in gaps)


def test_reader_is_imported_only_for_rinex_sessions(tmp_path: Path) -> None:
    capture = _write(tmp_path / "c.nmea", ["$GPGGA,000000.00,,,,,0,00,,,M,,M,,*66"])
    code = (
        "import sys\n"
        "from markovgps.drivers.sources import open_source\n"
        f"open_source('replay:{capture}')\n"
        "print(sorted(m for m in sys.modules if m.startswith('markovgps.drivers.rinex.')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "['markovgps.drivers.rinex.text']"
