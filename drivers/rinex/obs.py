"""RINEX 2.10/2.11 and 3.0x observation files to GPS observation epochs.

:class:`ObsReader` reads the header when it is created and then streams the epochs, so a
24 h 1 Hz file never sits in memory: :meth:`ObsReader.epochs` gives
:class:`~markovgps.core.gnss.types.ObservationEpoch` values (GPS satellites only), and
:meth:`ObsReader.raw_epochs` every satellite's every observation with its LLI and SSI (for
inspection and tests; slower).

Observation codes (GPS) and the fields they fill, first match wins:

=============  ===================  ====================
field          RINEX 2              RINEX 3
=============  ===================  ====================
``c1_m``       C1                   C1C
``p1_m``       P1                   C1W, C1P
``p2_m``       P2, then C2          C2W, C2P, then C2L
``d1_hz``      D1                   D1C
``snr1_dbhz``  S1                   S1C
=============  ===================  ====================

A value printed as blank or 0.0 is missing (both mean "not observed" in RINEX 2 and 3);
RINEX 2 S1 is receiver-dependent in principle (dB-Hz for every receiver we know).

Epochs. Event flag 0 and 1 (power failure before this epoch) are observation epochs; 2-5
(antenna moving, new site, header records, external event) carry that many special records,
of which header records (flags 3 and 4) are applied when they change the observation types;
6 (cycle-slip records) is skipped. Epoch times are converted to GPS time from the header's
time system (TIME OF FIRST OBS; by default the file's own system): GPS, GAL, QZS and IRN are
GPS time; BDT is GPS - 14 s; GLO is UTC (GPS = UTC + the header's LEAP SECONDS, else the
table of :mod:`markovgps.drivers.gpstime`).

Bad input never raises once the header is read: a line that should start an epoch and does
not, a satellite record whose numbers do not parse, or an epoch cut short by the next one
is counted (:attr:`ObsReader.counts`) and skipped; a truncated gzip ends the file with a
warning. Satellites of other systems are counted per system letter.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
import logging
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Self

from markovgps.core.errors import ProtocolError
from markovgps.core.gnss.types import ObservationEpoch, SatelliteObservation

from ..gpstime import SECONDS_PER_WEEK, leap_seconds_at_gps
from .text import fortran_float, full_year, gps_week_tow, header_lines, open_text

log = logging.getLogger(__name__)

RINEX2_SYSTEMS = "GRES"  # RINEX 2.11: GPS, GLONASS, Galileo, SBAS share one list of types
FIELD_CHARS = 16  # F14.3 value, LLI, SSI
VALUE_CHARS = 14
RINEX2_FIELDS_PER_LINE = 5
RINEX2_SATS_PER_LINE = 12
BDT_MINUS_GPS_S = -14.0

# field name -> candidate observation codes, in order of preference
GPS_CODES: Mapping[str, tuple[str, ...]] = {
    "c1_m": ("C1C", "C1"),
    "p1_m": ("C1W", "C1P", "P1"),
    "p2_m": ("C2W", "C2P", "P2", "C2L", "C2"),
    "d1_hz": ("D1C", "D1"),
    "snr1_dbhz": ("S1C", "S1"),
}
_DEFAULT_TIME_SYSTEM = {"G": "GPS", " ": "GPS", "M": "GPS", "R": "GLO", "E": "GAL", "C": "BDT",
                        "J": "QZS", "I": "IRN", "S": "GPS"}  # fmt: skip


@dataclass(frozen=True, slots=True)
class ObsHeader:
    """What the header says. ``obs_types`` maps a system letter to its observation codes in
    file order (a RINEX 2 file's one list is given for each of G, R, E and S).
    ``approx_position_ecef_m`` is APPROX POSITION XYZ (m, ECEF), ``first_obs`` TIME OF FIRST
    OBS as (year, month, day, hour, minute, second) in ``time_system``."""

    version: float
    system: str
    marker_name: str
    receiver_type: str
    approx_position_ecef_m: tuple[float, float, float] | None
    obs_types: Mapping[str, tuple[str, ...]]
    interval_s: float | None
    first_obs: tuple[int, int, int, int, int, float] | None
    time_system: str
    leap_seconds: int | None


@dataclass(frozen=True, slots=True)
class ObsValue:
    """One observation as printed: value (m, cycles, Hz or dB-Hz), LLI and SSI (None: blank)."""

    value: float
    lli: int | None
    ssi: int | None


@dataclass(frozen=True, slots=True)
class RawObsEpoch:
    """One epoch with everything in it: ``satellites`` maps ``"G05"`` to code -> value.
    ``clock_offset_s`` is the receiver clock offset the file reports (None: not given)."""

    gps_week: int
    tow_s: float
    flag: int
    clock_offset_s: float | None
    satellites: Mapping[str, Mapping[str, ObsValue]]


@dataclass(frozen=True, slots=True)
class ObsCounts:
    """What was read and skipped so far: observation ``epochs``, GPS satellite records,
    records of other systems by letter, malformed lines and satellite records, special
    event records (flags 2-5), cycle-slip epochs (flag 6) skipped, bad header lines."""

    epochs: int
    gps_records: int
    other_systems: Mapping[str, int]
    malformed_lines: int
    malformed_records: int
    event_records: int
    cycle_slip_epochs: int
    bad_header_lines: int


@dataclass(slots=True)
class _Epoch:
    gps_week: int
    tow_s: float
    flag: int
    clock_offset_s: float | None
    records: list[str]  # "G05" + the fields, FIELD_CHARS each (RINEX 2 continuations joined)


class _Lines:
    """The file's lines with push-back: an epoch cut short gives the lines that follow it
    back to the next one."""

    def __init__(self, stream: Iterator[str]) -> None:
        self._stream = stream
        self._back: list[str] = []

    def next(self) -> str | None:
        if self._back:
            return self._back.pop()
        return next(self._stream, None)

    def take(self, count: int) -> list[str]:
        """Up to ``count`` lines (fewer at the end of the file)."""
        if not self._back:
            return list(itertools.islice(self._stream, count))
        out = []
        for _ in range(count):
            line = self.next()
            if line is None:
                break
            out.append(line)
        return out

    def push_back(self, lines: list[str]) -> None:
        self._back.extend(reversed(lines))


class ObsReader:
    """A RINEX observation file, opened and its header read; a context manager.

    Raises :class:`~markovgps.core.errors.ProtocolError` when the file is not a RINEX 2/3
    observation file (or is Hatanaka-compressed), DeviceError when it cannot be read.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        text, first = open_text(path)
        self._text = text
        try:
            if first.file_type != "O":
                raise ProtocolError(
                    f"{self.path}: a RINEX {first.file_type!r} file, not observation data"
                )
            if not 2.0 <= first.version < 5.0:
                raise ProtocolError(f"{self.path}: RINEX version {first.version} not supported")
            self._v3 = first.version >= 3.0
            self._counts: collections.Counter[str] = collections.Counter()
            self._others: collections.Counter[str] = collections.Counter()
            self.header = self._read_header(first.version, first.system)
        except BaseException:
            text.close()
            raise
        self._slots = self._gps_slots(self.header.obs_types)
        offset = {"GPS": 0.0, "GAL": 0.0, "QZS": 0.0, "IRN": 0.0, "BDT": -BDT_MINUS_GPS_S}
        self._utc = self.header.time_system in ("GLO", "UTC")
        self._to_gps_s = offset.get(self.header.time_system, 0.0)
        if self.header.time_system not in offset and not self._utc:
            log.warning("%s: unknown time system %r, read as GPS time", self.path,
                        self.header.time_system)  # fmt: skip
        self._date_cache: tuple[tuple[int, int, int], int, float] | None = None

    # -- context manager --------------------------------------------------------------------

    def close(self) -> None:
        self._text.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:  # fmt: skip
        self.close()

    # -- public ------------------------------------------------------------------------------

    @property
    def counts(self) -> ObsCounts:
        """A snapshot of the counters."""
        c = self._counts
        return ObsCounts(
            epochs=c["epochs"],
            gps_records=c["gps_records"],
            other_systems=dict(self._others),
            malformed_lines=c["malformed_lines"],
            malformed_records=c["malformed_records"],
            event_records=c["event_records"],
            cycle_slip_epochs=c["cycle_slip_epochs"],
            bad_header_lines=c["bad_header_lines"],
        )

    def epochs(self) -> Iterator[ObservationEpoch]:
        """The observation epochs, GPS satellites only (see the module docstring for codes)."""
        others = self._others
        counts = self._counts
        satellite = SatelliteObservation
        for epoch in self._epochs():
            a0, a1, a2, a3, a4 = self._slots  # the types may change between epochs
            b0, b1, b2, b3, b4 = (a + VALUE_CHARS if a else 0 for a in self._slots)
            sats = []
            for rec in epoch.records:
                if rec[0] != "G":
                    others[rec[0]] += 1
                    continue
                # inlined for speed: a blank, absent or 0.0 value is None
                t0, t1, t2, t3, t4 = rec[a0:b0], rec[a1:b1], rec[a2:b2], rec[a3:b3], rec[a4:b4]
                try:
                    sats.append(
                        satellite(
                            int(rec[1:3]),
                            (float(t0) or None) if t0.strip() else None,
                            (float(t1) or None) if t1.strip() else None,
                            (float(t2) or None) if t2.strip() else None,
                            (float(t3) or None) if t3.strip() else None,
                            (float(t4) or None) if t4.strip() else None,
                        )
                    )
                except ValueError:
                    counts["malformed_records"] += 1
            counts["gps_records"] += len(sats)
            yield ObservationEpoch(epoch.gps_week, epoch.tow_s, tuple(sats))

    def raw_epochs(self) -> Iterator[RawObsEpoch]:
        """Every epoch with every satellite and observation code, values as printed."""
        for epoch in self._epochs():
            sats: dict[str, dict[str, ObsValue]] = {}
            for rec in epoch.records:
                types = self.header.obs_types.get(rec[0])
                if types is None:
                    self._counts["malformed_records"] += 1
                    continue
                try:
                    sats[rec[:3]] = _all_values(rec, types)
                except ValueError:
                    self._counts["malformed_records"] += 1
            gps = sum(1 for sat in sats if sat[0] == "G")
            self._counts["gps_records"] += gps
            for sat in sats:
                if sat[0] != "G":
                    self._others[sat[0]] += 1
            yield RawObsEpoch(epoch.gps_week, epoch.tow_s, epoch.flag, epoch.clock_offset_s, sats)

    # -- header ------------------------------------------------------------------------------

    def _read_header(self, version: float, system: str) -> ObsHeader:
        blank = ObsHeader(version, system, "", "", None, {}, None, None, "", None)
        types: dict[str, list[str]] = {}
        header = self._apply_header(header_lines(self._text), blank, types)
        if not types:
            raise ProtocolError(f"{self.path}: the header lists no observation types")
        return dataclasses.replace(
            header,
            obs_types={k: tuple(v) for k, v in types.items()},
            time_system=header.time_system or _DEFAULT_TIME_SYSTEM.get(system, "GPS"),
        )

    def _apply_header(
        self, lines: Iterator[tuple[str, str]], header: ObsHeader, types: dict[str, list[str]]
    ) -> ObsHeader:
        """``header`` with the records of ``lines``; observation types go to ``types`` (also
        for header records inside the file, event flags 3 and 4)."""
        current = ""  # the system of a RINEX 3 SYS / # / OBS TYPES continuation line
        replace = dataclasses.replace
        for content, label in lines:
            try:
                if label == "SYS / # / OBS TYPES":
                    if content[0] != " ":
                        current = content[0]
                        types[current] = []
                    elif not current:
                        raise ValueError("continuation without a system")
                    types[current] += content[7:].split()
                elif label == "# / TYPES OF OBSERV":
                    if content[:6].strip():
                        int(content[:6])
                        for sys in RINEX2_SYSTEMS:
                            types[sys] = []
                    elif not types:
                        raise ValueError("continuation without a count")
                    for sys in RINEX2_SYSTEMS:
                        types[sys] += content[6:].split()
                elif label == "APPROX POSITION XYZ":
                    xyz = (float(content[0:14]), float(content[14:28]), float(content[28:42]))
                    header = replace(header, approx_position_ecef_m=xyz)
                elif label == "INTERVAL":
                    header = replace(header, interval_s=float(content[:10]))
                elif label == "TIME OF FIRST OBS":
                    y, mo, d, h, mi = (int(content[k : k + 6]) for k in range(0, 30, 6))
                    first = (y, mo, d, h, mi, float(content[30:43]))
                    header = replace(header, first_obs=first, time_system=content[48:51].strip())
                elif label == "LEAP SECONDS":
                    header = replace(header, leap_seconds=int(content[:6]))
                elif label == "MARKER NAME":
                    header = replace(header, marker_name=content.strip())
                elif label == "REC # / TYPE / VERS":
                    header = replace(header, receiver_type=content[20:40].strip())
            except (ValueError, IndexError):
                self._counts["bad_header_lines"] += 1
                log.warning("%s: unreadable header line %r", self.path, content + label)
        return header

    @staticmethod
    def _gps_slots(obs_types: Mapping[str, tuple[str, ...]]) -> tuple[int, int, int, int, int]:
        """Column offsets in a satellite record of c1, p1, p2, d1, snr1 (0: not in the file,
        which slices as an empty field)."""
        gps = obs_types.get("G", ())
        out = []
        for candidates in GPS_CODES.values():
            index = next((gps.index(code) for code in candidates if code in gps), None)
            out.append(0 if index is None else 3 + FIELD_CHARS * index)
        return out[0], out[1], out[2], out[3], out[4]

    # -- epochs ------------------------------------------------------------------------------

    def _gps_time(self, y: int, mo: int, d: int, h: int, mi: int, sec: float) -> tuple[int, float]:
        cache = self._date_cache
        if cache is None or cache[0] != (y, mo, d):
            week, day_s = gps_week_tow(y, mo, d, 0, 0, 0.0)
            cache = self._date_cache = ((y, mo, d), week, day_s)
        week, tow = cache[1], cache[2] + h * 3600 + mi * 60 + sec
        if self._utc:
            gps_s = week * SECONDS_PER_WEEK + tow
            leap = self.header.leap_seconds
            tow += leap if leap is not None else leap_seconds_at_gps(gps_s + 0.0)
        else:
            tow += self._to_gps_s
        if not 0.0 <= tow < SECONDS_PER_WEEK:
            extra, tow = divmod(tow, SECONDS_PER_WEEK)
            week += int(extra)
        return week, tow

    def _epochs(self) -> Iterator[_Epoch]:
        lines = _Lines(iter(self._text))
        parse = self._epoch_v3 if self._v3 else self._epoch_v2
        while True:
            line = lines.next()
            if line is None:
                return
            epoch = parse(line, lines)
            if epoch is not None:
                self._counts["epochs"] += 1
                yield epoch

    def _special_records(self, flag: int, count: int, lines: _Lines) -> None:
        """Event flags 2-5: ``count`` special records; 3 and 4 may change the header."""
        records = []
        for _ in range(count):
            line = lines.next()
            if line is None:
                break
            records.append(line.rstrip("\r\n"))
        self._counts["event_records"] += len(records)
        if flag in (3, 4):
            types = {k: list(v) for k, v in self.header.obs_types.items()}
            before = {k: list(v) for k, v in types.items()}
            header = ((r[:60], r[60:].strip()) for r in records)
            updated = self._apply_header(header, self.header, types)
            if types != before:
                log.info("%s: observation types changed in the file", self.path)
                updated = dataclasses.replace(
                    updated, obs_types={k: tuple(v) for k, v in types.items()}
                )
                self._slots = self._gps_slots(updated.obs_types)
            self.header = updated

    def _epoch_v3(self, line: str, lines: _Lines) -> _Epoch | None:
        if line[:1] != ">":
            self._counts["malformed_lines"] += 1
            return None
        try:
            flag = int(line[31:32])
            count = int(line[32:35])
            if flag in (0, 1, 6):
                week, tow = self._gps_time(
                    int(line[2:6]), int(line[7:9]), int(line[10:12]), int(line[13:15]),
                    int(line[16:18]), float(line[18:29]),
                )  # fmt: skip
            clock_text = line[41:56].strip()
            clock = float(clock_text) if clock_text else None
        except ValueError:
            self._counts["malformed_lines"] += 1
            return None
        if flag not in (0, 1, 6):
            self._special_records(flag, count, lines)
            return None
        records = lines.take(count)
        for k, rec in enumerate(records):
            if rec[:1] == ">":  # the next epoch started early: this one was cut short
                lines.push_back(records[k:])
                del records[k:]
                break
        if len(records) < count:
            self._counts["malformed_records"] += count - len(records)
        if flag == 6:
            self._counts["cycle_slip_epochs"] += 1
            return None
        return _Epoch(week, tow, flag, clock, records)

    def _epoch_v2(self, line: str, lines: _Lines) -> _Epoch | None:
        head = _v2_epoch_head(line)
        if head is None:
            self._counts["malformed_lines"] += 1
            return None
        flag, count = head
        if flag not in (0, 1, 6):
            self._special_records(flag, count, lines)
            return None
        try:
            week, tow = self._gps_time(
                full_year(int(line[1:3])), int(line[4:6]), int(line[7:9]), int(line[10:12]),
                int(line[13:15]), float(line[15:26]),
            )  # fmt: skip
            clock_text = line[68:80].strip()
            clock = float(clock_text) if clock_text else None
        except ValueError:
            self._counts["malformed_lines"] += 1
            return None
        sat_text = line[32:68].rstrip("\r\n")
        for _ in range((count - 1) // RINEX2_SATS_PER_LINE):
            more = lines.next()
            if more is None:
                return None
            sat_text += more[32:68].rstrip("\r\n").ljust(36)
        sats = [_v2_sat(sat_text[3 * k : 3 * k + 3]) for k in range(count)]
        n_types = len(self.header.obs_types["G"])
        per_sat = max(1, -(-n_types // RINEX2_FIELDS_PER_LINE))
        records = []
        for sat in sats:
            parts = []
            for _ in range(per_sat):
                data = lines.next()
                if data is None:
                    break
                if _v2_epoch_head(data) is not None:
                    lines.push_back([data])
                    break
                parts.append(data.rstrip("\r\n").ljust(RINEX2_FIELDS_PER_LINE * FIELD_CHARS))
            if len(parts) < per_sat:
                break
            records.append(sat + "".join(parts))
        self._counts["malformed_records"] += len(sats) - len(records)
        if flag == 6:
            self._counts["cycle_slip_epochs"] += 1
            return None
        return _Epoch(week, tow, flag, clock, records)


def _v2_epoch_head(line: str) -> tuple[int, int] | None:
    """(flag, count) when ``line`` is a RINEX 2 epoch line, else None."""
    if len(line) < 32 or line[28] not in "0123456" or not line[29:32].strip().isdigit():
        return None
    if line[18] != "." and not (line[28] in "2345" and not line[:26].strip()):
        return None
    return int(line[28]), int(line[29:32])


def _v2_sat(text: str) -> str:
    """A RINEX 2 satellite id (``G 3``, `` 3``, ``G03``) as RINEX 3 writes it (``G03``)."""
    system = text[0] if text[0] != " " else "G"
    return f"{system}{text[1:3].replace(' ', '0')}"


def _all_values(rec: str, types: tuple[str, ...]) -> dict[str, ObsValue]:
    out = {}
    for k, code in enumerate(types):
        start = 3 + FIELD_CHARS * k
        text = rec[start : start + VALUE_CHARS]
        if not text.strip():
            continue
        lli = rec[start + VALUE_CHARS : start + VALUE_CHARS + 1]
        ssi = rec[start + VALUE_CHARS + 1 : start + FIELD_CHARS]
        out[code] = ObsValue(
            fortran_float(text),
            int(lli) if lli.isdigit() else None,
            int(ssi) if ssi.isdigit() else None,
        )
    return out
