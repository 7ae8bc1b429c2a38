"""A small RINEX 3 observation/navigation reader for cross-checks against RTKLIB.

Only what the DCOL tests need: GPS observation epochs (value, LLI, SSI per
observation type), GPS broadcast ephemerides, and the ION/UTC/leap-second
header lines. Every number is returned together with the half-unit of its last
printed digit, so a test can compare to RINEX's printed precision exactly.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field
from pathlib import Path

GPS_EPOCH = dt.datetime(1980, 1, 6)


@dataclass(frozen=True, slots=True)
class Printed:
    """A number as printed: its value and the tolerance its last digit implies."""

    value: float
    half_unit: float

    def matches(self, expected: float) -> bool:
        """True when ``expected`` rounds to what was printed (allowing 1e-12 relative slack)."""
        return abs(self.value - expected) <= self.half_unit + 1e-12 * abs(expected)


def parse_number(text: str) -> Printed:
    """A Fortran F/E/D field (``' .450000000000D+02'``, ``'  -1234.500'``)."""
    s = text.strip().upper().replace("D", "E")
    mantissa, _, exponent = s.partition("E")
    decimals = len(mantissa.partition(".")[2]) if "." in mantissa else 0
    exp = int(exponent) if exponent else 0
    return Printed(float(s), 0.5 * 10.0 ** (exp - decimals))


@dataclass(frozen=True, slots=True)
class Observation:
    value: Printed
    lli: int | None
    ssi: int | None


@dataclass(frozen=True, slots=True)
class ObsEpoch:
    """One epoch: GPS time as (week, seconds of week) and observations per satellite."""

    gps_week: int
    tow_s: float
    sats: dict[str, dict[str, Observation]]


@dataclass(slots=True)
class ObsFile:
    types: dict[str, list[str]] = field(default_factory=dict)
    epochs: list[ObsEpoch] = field(default_factory=list)


def _gps_week_tow(calendar: list[int], sec: float) -> tuple[int, float]:
    y, mo, d, h, mi = calendar
    delta = dt.datetime(y, mo, d, h, mi) - GPS_EPOCH
    seconds = delta.days * 86400 + delta.seconds + sec
    week = int(seconds // 604800)
    return week, seconds - week * 604800


def read_obs(path: Path) -> ObsFile:
    lines = path.read_text().splitlines()
    out = ObsFile()
    i = 0
    last_sys = ""
    while i < len(lines):
        line = lines[i]
        label = line[60:].strip()
        i += 1
        if label == "SYS / # / OBS TYPES":
            if line[0] != " ":
                last_sys = line[0]
                out.types[last_sys] = []
            out.types[last_sys] += line[7:60].split()
        elif label == "END OF HEADER":
            break
    while i < len(lines):
        line = lines[i]
        i += 1
        if not line.startswith(">"):
            continue
        fields = line[2:29].split()
        count = int(line[32:35])
        week, tow = _gps_week_tow([int(x) for x in fields[:5]], float(fields[5]))
        sats: dict[str, dict[str, Observation]] = {}
        for line in lines[i : i + count]:
            sat = line[:3]
            obs: dict[str, Observation] = {}
            for k, kind in enumerate(out.types[sat[0]]):
                chunk = line[3 + 16 * k : 3 + 16 * (k + 1)].ljust(16)
                if chunk[:14].strip():
                    lli = int(chunk[14]) if chunk[14].strip() else None
                    ssi = int(chunk[15]) if chunk[15].strip() else None
                    obs[kind] = Observation(parse_number(chunk[:14]), lli, ssi)
            sats[sat] = obs
        i += count
        out.epochs.append(ObsEpoch(week, tow, sats))
    return out


@dataclass(slots=True)
class NavFile:
    ion: dict[str, list[Printed]] = field(default_factory=dict)  # "GPSA"/"GPSB"
    time_corr: dict[str, tuple[Printed, Printed, int, int]] = field(default_factory=dict)
    leap_s: int | None = None
    # (sat, toc calendar (y, m, d, h, mi, s)) -> 29 broadcast-orbit values in RINEX order
    ephemerides: dict[str, tuple[tuple[int, ...], list[Printed]]] = field(default_factory=dict)


def read_nav(path: Path) -> NavFile:
    lines = path.read_text().splitlines()
    out = NavFile()
    i = 0
    while i < len(lines):
        line = lines[i]
        label = line[60:].strip()
        i += 1
        if label == "IONOSPHERIC CORR":
            out.ion[line[:4]] = [parse_number(x) for x in line[:60].split()[1:5]]
        elif label == "TIME SYSTEM CORR":
            parts = line[:60].split()
            out.time_corr[parts[0]] = (
                parse_number(parts[1]),
                parse_number(parts[2]),
                int(parts[3]),
                int(parts[4]),
            )
        elif label == "LEAP SECONDS":
            out.leap_s = int(line[:6])
        elif label == "END OF HEADER":
            break
    while i < len(lines):
        head = lines[i]
        if not head.startswith("G"):
            i += 1
            continue
        sat = head[:3]
        toc = tuple(int(x) for x in head[4:23].split())
        values = [parse_number(head[23 + 19 * k : 42 + 19 * k]) for k in range(3)]
        for line in lines[i + 1 : i + 8]:
            for k in range(4):
                field_text = line[4 + 19 * k : 23 + 19 * k]
                if field_text.strip():
                    values.append(parse_number(field_text))
        out.ephemerides[sat] = (toc, values)
        i += 8
    return out
