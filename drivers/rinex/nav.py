"""RINEX navigation files (2.x GPS ``N``, 3.0x ``N`` GPS or mixed) to GPS ephemerides.

:func:`read_nav` returns a :class:`NavData`: every GPS broadcast ephemeris as a
:class:`~markovgps.core.gnss.types.GpsEphemeris` (file order, exact repeats dropped), the
Klobuchar and GPS-UTC parameters as an :class:`~markovgps.core.gnss.types.IonUtc`, and the
leap seconds. Records of other systems (GLONASS, Galileo, BeiDou, QZSS, SBAS, IRNSS) and
RINEX 2 GLONASS/SBAS files (types ``G``/``H``) are skipped with a count per system letter.

Field conventions (RINEX gives angles in radians and times in seconds already):

* ``toc_s`` is the seconds of week of the record's epoch (the clock reference time),
  ``toe_s`` and ``tow_s`` (transmission time of message) are rounded to whole seconds, as
  the type holds them. RINEX's week goes with t_oe and its transmission time counts from
  that week's start (negative when sent the week before); the type's ``week``/``tow_s``
  are the transmission week and time of week, so a negative time moves to the week before
  (:func:`markovgps.core.gnss.ephemeris.toe_gps_s` puts t_oe back in RINEX's week).
* ``flags`` is rebuilt in the layout of Trimble's 0x55 word that the type decodes: bit 0 the
  L2 P data flag, bits 1-2 the codes on L2, bits 4-9 the 6-bit health (RINEX's value masked
  to 6 bits: RTKLIB writes a seventh bit, see tests/test_drivers_dcol_rtklib.py), bit 10
  the fit interval flag (1 when the fit interval exceeds 4 h), bits 11-14 the URA index:
  the smallest index whose IS-GPS-200 bound (2.4, 3.4, 4.85, 6.85, 9.65, 13.65, 24, 48, ...
  6144 m) holds RINEX's "SV accuracy" in metres.
* :class:`IonUtc`: ``alpha``/``beta`` from ION ALPHA/ION BETA (RINEX 2) or IONOSPHERIC CORR
  GPSA/GPSB (RINEX 3); ``a0_s``, ``a1_s_per_s``, ``tot_s``, ``wn_t`` from DELTA-UTC: A0,A1,T,W
  (RINEX 2) or TIME SYSTEM CORR GPUT (RINEX 3); ``delta_t_ls_s`` from LEAP SECONDS, and
  RINEX 3's optional future leap second, its week and day into ``delta_t_lsf_s``, ``wn_lsf``,
  ``dn`` (absent: the current value, ``wn_t`` and 0). RINEX does not give ``ion_time_s``
  (0.0). Weeks are stored modulo 256, the broadcast 8-bit values the type documents.
  ``ion_utc`` is None when the header lacks the ionosphere parameters (a zero Klobuchar
  model is not "no model": it still delays every signal by 5 ns); the leap seconds are then
  in ``NavData.leap_seconds`` alone.

A record that does not parse, or is cut short by the next record, is counted
(``NavData.malformed_records``) and skipped.
"""

from __future__ import annotations

import collections
import logging
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

from markovgps.core.errors import ProtocolError
from markovgps.core.gnss.types import GpsEphemeris, IonUtc

from ..gpstime import SECONDS_PER_WEEK
from .text import fortran_float, full_year, gps_week_tow, header_lines, open_text

log = logging.getLogger(__name__)

URA_BOUNDS_M = (2.4, 3.4, 4.85, 6.85, 9.65, 13.65, 24.0, 48.0, 96.0, 192.0, 384.0, 768.0,
                1536.0, 3072.0, 6144.0)  # fmt: skip
FIT_INTERVAL_NOMINAL_H = 4.0
NUMBER_CHARS = 19
HALF_WEEK_S = SECONDS_PER_WEEK / 2
# lines per record after the first, by RINEX 3 system letter
RINEX3_ORBIT_LINES = {"G": 7, "E": 7, "J": 7, "C": 7, "I": 7, "R": 3, "S": 3}
RINEX2_ORBIT_LINES = {"N": 7, "G": 3, "H": 3}  # file type -> lines after the first
RINEX2_SYSTEM = {"N": "G", "G": "R", "H": "S"}


@dataclass(frozen=True, slots=True)
class NavData:
    """A navigation file's content; ``skipped`` counts other systems' records by letter."""

    ephemerides: tuple[GpsEphemeris, ...]
    ion_utc: IonUtc | None
    leap_seconds: int | None
    skipped: Mapping[str, int]
    malformed_records: int
    duplicates: int


def read_nav(path: str | Path) -> NavData:
    """Read a RINEX 2 or 3 navigation file (plain or gzip); see the module docstring.

    Raises ProtocolError when the file is not a RINEX 2/3 navigation file.
    """
    name = str(path)
    text, first = open_text(path)
    with text:
        v3 = first.version >= 3.0
        if not 2.0 <= first.version < 4.0:
            raise ProtocolError(f"{name}: RINEX navigation version {first.version} not supported")
        if first.file_type not in ("N", "G", "H") or (v3 and first.file_type != "N"):
            raise ProtocolError(f"{name}: a RINEX {first.file_type!r} file, not navigation data")
        header = _read_header(header_lines(text), name)
        skipped: collections.Counter[str] = collections.Counter()
        malformed = 0
        seen: set[GpsEphemeris] = set()
        duplicates = 0
        ephemerides: list[GpsEphemeris] = []
        for system, lines in _records(_lines(text), v3, first.file_type):
            if system is None:
                malformed += 1
                continue
            if system != "G":
                skipped[system] += 1
                continue
            try:
                eph = _gps_ephemeris(lines, v3)
            except (ValueError, IndexError):
                malformed += 1
                continue
            if eph in seen:
                duplicates += 1
                continue
            seen.add(eph)
            ephemerides.append(eph)
    if malformed:
        log.warning("%s: %d malformed navigation records skipped", name, malformed)
    return NavData(
        ephemerides=tuple(ephemerides),
        ion_utc=_ion_utc(header),
        leap_seconds=_int_or_none(header.get("leap")),
        skipped=dict(skipped),
        malformed_records=malformed,
        duplicates=duplicates,
    )


def _lines(text: Iterator[str]) -> Iterator[str]:
    for line in text:
        yield line.rstrip("\r\n")


def _records(
    lines: Iterator[str], v3: bool, file_type: str
) -> Iterator[tuple[str | None, list[str]]]:
    """(system letter, the record's lines) per record; (None, lines) for a broken one."""
    pending: str | None = None
    while True:
        line = pending if pending is not None else next(lines, None)
        pending = None
        if line is None:
            return
        if not line.strip():
            continue
        if v3:
            system = line[0]
            orbit_lines = RINEX3_ORBIT_LINES.get(system)
            is_start = system.isalpha()
        else:
            system = RINEX2_SYSTEM[file_type]
            orbit_lines = RINEX2_ORBIT_LINES[file_type]
            is_start = line[:2].strip().isdigit()
        if not is_start or orbit_lines is None:
            yield None, [line]
            continue
        record = [line]
        indent = 4 if v3 else 3
        for _ in range(orbit_lines):
            more = next(lines, None)
            if more is None:
                break
            if more[:indent].strip():  # the next record started early
                pending = more
                break
            record.append(more)
        if len(record) < orbit_lines + 1 and system == "G":
            yield None, record
        else:
            yield system, record


def _numbers(line: str, start: int, count: int) -> list[float]:
    out = []
    for k in range(count):
        field = line[start + NUMBER_CHARS * k : start + NUMBER_CHARS * (k + 1)]
        out.append(fortran_float(field) if field.strip() else 0.0)
    return out


def _gps_ephemeris(lines: list[str], v3: bool) -> GpsEphemeris:
    head = lines[0]
    if v3:
        prn = int(head[1:3])
        toc = (int(head[4:8]), int(head[9:11]), int(head[12:14]), int(head[15:17]),
               int(head[18:20]), float(head[21:23]))  # fmt: skip
        values = _numbers(head, 23, 3)
        indent = 4
    else:
        prn = int(head[0:2])
        toc = (full_year(int(head[3:5])), int(head[6:8]), int(head[9:11]), int(head[12:14]),
               int(head[15:17]), float(head[17:22]))  # fmt: skip
        values = _numbers(head, 22, 3)
        indent = 3
    for line in lines[1:]:
        values += _numbers(line, indent, 4)
    if not 1 <= prn <= 32:
        raise ValueError(f"GPS PRN {prn}")
    _week, toc_s = gps_week_tow(*toc)
    (af0, af1, af2, iode, crs, dn, m0, cuc, ecc, cus, sqrt_a, toe, cic, omg0, cis, i0, crc,
     omg, omgd, idot, l2_codes, week, l2p, accuracy_m, health, tgd, iodc, ttm,
     fit_h) = values[:29]  # fmt: skip
    ura = next((k for k, bound in enumerate(URA_BOUNDS_M) if accuracy_m <= bound), 15)
    fit_flag = 1 if fit_h > FIT_INTERVAL_NOMINAL_H else 0
    flags = (
        (int(l2p) & 1)
        | (int(l2_codes) & 3) << 1
        | (int(health) & 0x3F) << 4
        | fit_flag << 10
        | ura << 11
    )
    week_sent, tow_sent = _transmission_week_tow(int(week), ttm, toe)
    return GpsEphemeris(
        prn=prn,
        week=week_sent,
        iodc=int(iodc),
        iode=int(iode),
        tow_s=tow_sent,
        toc_s=round(toc_s),
        toe_s=round(toe),
        tgd_s=tgd,
        af2_s_per_s2=af2,
        af1_s_per_s=af1,
        af0_s=af0,
        crs_m=crs,
        delta_n_rad_per_s=dn,
        m0_rad=m0,
        cuc_rad=cuc,
        eccentricity=ecc,
        cus_rad=cus,
        sqrt_a_sqrt_m=sqrt_a,
        cic_rad=cic,
        omega0_rad=omg0,
        cis_rad=cis,
        i0_rad=i0,
        crc_m=crc,
        omega_rad=omg,
        omega_dot_rad_per_s=omgd,
        idot_rad_per_s=idot,
        flags=flags,
    )


def _transmission_week_tow(week: int, ttm_s: float, toe_s: float) -> tuple[int, int]:
    """RINEX's week (the week of t_oe) and transmission time (seconds from the start of that
    week, negative when sent in the week before) as the type holds them: the transmission
    week and a time of week in [0, 604800). An unknown transmission time (RINEX writes
    0.9999e9) or one more than half a week from t_oe is replaced by t_oe."""
    if not abs(ttm_s - toe_s) <= HALF_WEEK_S:
        ttm_s = toe_s
    extra, tow_s = divmod(round(ttm_s), SECONDS_PER_WEEK)
    return week + extra, tow_s


def _read_header(lines: Iterator[tuple[str, str]], name: str) -> dict[str, list[float]]:
    """The ionosphere, UTC and leap-second header records as numbers, keyed by kind."""
    out: dict[str, list[float]] = {}
    for content, label in lines:
        try:
            if label == "ION ALPHA":
                out["alpha"] = _fixed(content, 2, 12, 4)
            elif label == "ION BETA":
                out["beta"] = _fixed(content, 2, 12, 4)
            elif label == "IONOSPHERIC CORR" and content[:4] in ("GPSA", "GPSB"):
                out["alpha" if content[3] == "A" else "beta"] = _fixed(content, 5, 12, 4)
            elif label == "DELTA-UTC: A0,A1,T,W":
                out["utc"] = [fortran_float(content[3:22]), fortran_float(content[22:41]),
                              float(content[41:50]), float(content[50:59])]  # fmt: skip
            elif label == "TIME SYSTEM CORR" and content[:4] == "GPUT":
                out["utc"] = [fortran_float(content[5:22]), fortran_float(content[22:38]),
                              float(content[38:45]), float(content[45:50])]  # fmt: skip
            elif label == "LEAP SECONDS":
                out["leap"] = [float(x) for x in content[:24].split()]
        except (ValueError, IndexError):
            log.warning("%s: unreadable header line %r", name, content + label)
    return out


def _fixed(content: str, start: int, width: int, count: int) -> list[float]:
    return [fortran_float(content[start + width * k : start + width * (k + 1)])
            for k in range(count)]  # fmt: skip


def _int_or_none(values: list[float] | None) -> int | None:
    return int(values[0]) if values else None


def _ion_utc(header: Mapping[str, list[float]]) -> IonUtc | None:
    if "alpha" not in header or "beta" not in header:
        return None
    alpha = header.get("alpha", [0.0] * 4)
    beta = header.get("beta", [0.0] * 4)
    a0, a1, tot, wn_t = header.get("utc", [0.0] * 4)
    leap = header.get("leap", [])
    delta_t_ls = leap[0] if leap else 0.0
    delta_t_lsf = leap[1] if len(leap) > 1 else delta_t_ls
    wn_lsf = leap[2] if len(leap) > 2 else wn_t
    dn = leap[3] if len(leap) > 3 else 0.0
    return IonUtc(
        alpha=(alpha[0], alpha[1], alpha[2], alpha[3]),
        beta=(beta[0], beta[1], beta[2], beta[3]),
        a0_s=a0,
        a1_s_per_s=a1,
        tot_s=tot,
        delta_t_ls_s=delta_t_ls,
        delta_t_lsf_s=delta_t_lsf,
        ion_time_s=0.0,
        wn_t=int(wn_t) % 256,
        wn_lsf=int(wn_lsf) % 256,
        dn=int(dn),
    )
