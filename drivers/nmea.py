"""Lean NMEA-0183 sentence decoder (the daemon's hot path).

:func:`parse_sentence` takes the payload of a framed sentence (the text between ``$`` and
``*``; the framer has already checked the checksum) and returns one typed record with only
what epoch assembly needs, converted to SI units. pynmeagps is the reference parser; it
costs 70-115 us a sentence, this one a few microseconds, and
``tests/test_drivers_nmea.py`` checks that both agree on every sentence of the recorded
logs.

Decoded (any talker: GP, GN, GL, GA, GB, BD, QZ, ...):

* GGA, RMC, GLL, GNS -> :class:`NmeaPosition`
* Trimble ``$PTNL,GGK`` -> :class:`NmeaPosition` (height with its ``EHT``/``GHT`` prefix)
* Trimble ``$PTNL,PJK`` -> :class:`NmeaGrid` (local grid; only its time and quality are
  used by epoch assembly)
* Garmin ``$PGRMZ`` -> :class:`NmeaAltitude` (altitude in feet, MSL as gpsd takes it, and the
  fix dimension)
* GSA -> :class:`NmeaGsa`, GSV -> :class:`NmeaGsv`, GST -> :class:`NmeaGst`,
  ZDA -> :class:`NmeaZda`, VTG -> :class:`NmeaVtg`

Everything else (other proprietary sentences, AIS ``!`` lines, TXT, ...) returns ``None``.

Rules, chosen to match gpsd where the two reference parsers differ:

* An empty field is ``None``. A malformed field that the record needs (a time that is not
  ``hhmmss[.s]``, a non-numeric number, a hemisphere other than N/S/E/W) raises
  :class:`NmeaFieldError` and the sentence is rejected as a whole: a half-decoded
  sentence would put wrong values into an epoch. (pynmeagps keeps such sentences with the
  field set to ``""`` for times and positions; see the agreement test's table.)
* Missing trailing fields are treated as empty (both pynmeagps and gpsd accept short
  sentences).
* DOPs of 99 or more mean "invalid" (receivers send 99.99) and become ``None``, as in gpsd.
* A GSA with fewer than 18 fields is ignored (gpsd: malformed, e.g. the i.Trek M3's
  ``$GPGSA,A,1,,,,``); a GSV whose field count is not 4n (+1 for the NMEA 4.10 signal ID)
  is malformed.
* Speeds are converted from knots (RMC, VTG) or km/h (VTG when knots are absent) to m/s.
* RMC's magnetic variation is east-positive (gpsd's TPV ``magvar``); 0.0 counts as absent, as
  gpsd reads it (receivers send ``0.0,E`` for "unknown").
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

from markovgps.core.errors import ProtocolError

from .epoch import FixStatus

KNOT_MPS = 1852.0 / 3600.0
FOOT_M = 0.3048
MAGVAR_UNKNOWN_DEG = 0.09  # gpsd: a variation this small is a receiver's "0.0,E" placeholder
KMH_MPS = 1.0 / 3.6
DOP_INVALID = 99.0


class NmeaFieldError(ProtocolError):
    """A field of an NMEA sentence does not have the form its sentence type requires."""


@dataclass(frozen=True, slots=True)
class NmeaPosition:
    """A time-tagged position sentence: GGA, RMC, GLL, GNS or Trimble GGK.

    ``tod_ms`` is UTC time of day in milliseconds; ``date`` is (year, month, day) with the
    year as sent (two digits for RMC and GGK, so < 100). ``valid`` is the receiver's own
    validity flag (GGA/GGK quality > 0, RMC/GLL status A, GNS mode not N). ``status`` comes
    from the GGA/GGK quality or the FAA mode indicator.
    """

    sentence: str
    talker: str
    tod_ms: int | None
    date: tuple[int, int, int] | None = None
    valid: bool = False
    lat_deg: float | None = None
    lon_deg: float | None = None
    status: FixStatus = FixStatus.UNKNOWN
    alt_msl_m: float | None = None
    alt_hae_m: float | None = None
    geoid_sep_m: float | None = None
    satellites_used: int | None = None
    hdop: float | None = None
    speed_mps: float | None = None
    track_deg: float | None = None
    magvar_deg: float | None = None  # magnetic variation, + east (RMC)


@dataclass(frozen=True, slots=True)
class NmeaAltitude:
    """Garmin ``$PGRMZ``: altitude (m, from feet; MSL as gpsd reads it) and the fix dimension
    (``nav_mode`` 1 none, 2 2D, 3 3D), for the current cycle."""

    alt_msl_m: float | None
    nav_mode: int | None


@dataclass(frozen=True, slots=True)
class NmeaGrid:
    """Trimble ``$PTNL,PJK``: local grid coordinates (northing/easting in metres)."""

    tod_ms: int | None
    date: tuple[int, int, int] | None
    northing_m: float | None
    easting_m: float | None
    status: FixStatus
    satellites_used: int | None
    height_m: float | None


@dataclass(frozen=True, slots=True)
class NmeaGsa:
    """GSA: fix dimension (``nav_mode`` 1 none, 2 2D, 3 3D), satellites used, DOPs."""

    talker: str
    nav_mode: int | None
    prns: tuple[int, ...]
    pdop: float | None
    hdop: float | None
    vdop: float | None
    system_id: int | None


@dataclass(frozen=True, slots=True)
class SatelliteView:
    """One satellite block of a GSV sentence (degrees, dB-Hz)."""

    prn: int
    elevation_deg: float | None
    azimuth_deg: float | None
    snr_dbhz: float | None


@dataclass(frozen=True, slots=True)
class NmeaGsv:
    """One GSV sentence: part ``msg_num`` of ``msg_count``, up to four satellites."""

    talker: str
    msg_count: int
    msg_num: int
    in_view: int | None
    satellites: tuple[SatelliteView, ...]
    signal_id: int | None


@dataclass(frozen=True, slots=True)
class NmeaGst:
    """GST: the receiver's 1-sigma error estimates in metres (orientation in degrees)."""

    tod_ms: int | None
    rms_m: float | None
    major_m: float | None
    minor_m: float | None
    orient_deg: float | None
    lat_m: float | None
    lon_m: float | None
    alt_m: float | None


@dataclass(frozen=True, slots=True)
class NmeaZda:
    """ZDA: UTC time of day and the full date (four-digit year)."""

    tod_ms: int | None
    date: tuple[int, int, int] | None


@dataclass(frozen=True, slots=True)
class NmeaVtg:
    """VTG: course over ground (true, degrees) and ground speed (m/s)."""

    track_deg: float | None
    speed_mps: float | None
    valid: bool


NmeaRecord = (
    NmeaPosition | NmeaGrid | NmeaGsa | NmeaGsv | NmeaGst | NmeaZda | NmeaVtg | NmeaAltitude
)

_GGA_STATUS = {
    0: FixStatus.UNKNOWN,
    1: FixStatus.AUTONOMOUS,
    2: FixStatus.DGPS,
    3: FixStatus.PPS_FIX,
    4: FixStatus.RTK_FIXED,
    5: FixStatus.RTK_FLOAT,
    6: FixStatus.DEAD_RECKONING,
    7: FixStatus.TIME_ONLY,
    8: FixStatus.SIMULATED,
}
# Trimble GGK/PJK quality indicator.
_GGK_STATUS = {
    0: FixStatus.UNKNOWN,
    1: FixStatus.AUTONOMOUS,
    2: FixStatus.RTK_FLOAT,
    3: FixStatus.RTK_FIXED,
    4: FixStatus.DGPS,
    5: FixStatus.DGPS,  # SBAS
    6: FixStatus.RTK_FLOAT,  # network float
    7: FixStatus.RTK_FIXED,  # network fixed
    8: FixStatus.RTK_FLOAT,
    9: FixStatus.RTK_FIXED,
    10: FixStatus.DGPS,  # OmniSTAR HP/XP
    11: FixStatus.DGPS,  # OmniSTAR VBS
    12: FixStatus.RTK_FIXED,  # location RTK
    13: FixStatus.DGPS,  # beacon DGPS
}
# FAA mode indicator (NMEA 2.3+), as gpsd maps it.
_FAA_STATUS = {
    "A": FixStatus.AUTONOMOUS,
    "D": FixStatus.DGPS,
    "E": FixStatus.DEAD_RECKONING,
    "F": FixStatus.RTK_FLOAT,
    "R": FixStatus.RTK_FIXED,
    "P": FixStatus.DGPS,
    "M": FixStatus.SIMULATED,
    "S": FixStatus.SIMULATED,
    "N": FixStatus.UNKNOWN,
    "C": FixStatus.UNKNOWN,
    "U": FixStatus.UNKNOWN,
}


def _pad(fields: list[str], count: int) -> list[str]:
    if len(fields) < count:
        fields.extend([""] * (count - len(fields)))
    return fields


def _float(text: str) -> float | None:
    if not text:
        return None
    try:
        return float(text)
    except ValueError:
        raise NmeaFieldError(f"not a number: {text!r}") from None


def _int(text: str) -> int | None:
    if not text:
        return None
    try:
        return int(text)
    except ValueError:
        raise NmeaFieldError(f"not an integer: {text!r}") from None


def _dop(text: str) -> float | None:
    value = _float(text)
    return None if value is None or value >= DOP_INVALID else value


@functools.lru_cache(maxsize=16)
def _tod_ms(text: str) -> int | None:
    """``hhmmss[.s...]`` -> milliseconds of the UTC day (cached: a cycle's sentences carry
    the same time)."""
    if not text:
        return None
    if len(text) < 6 or not text[:6].isdigit() or (len(text) > 6 and text[6] != "."):
        raise NmeaFieldError(f"bad time: {text!r}")
    hhmmss = int(text[:6])
    hours, minutes, seconds = hhmmss // 10_000, hhmmss // 100 % 100, hhmmss % 100
    if hours > 23 or minutes > 59 or seconds > 60:
        raise NmeaFieldError(f"bad time: {text!r}")
    millis = 0
    if len(text) > 7:
        fraction = text[7:]
        if not fraction.isdigit():
            raise NmeaFieldError(f"bad time: {text!r}")
        millis = round(int(fraction) * 10 ** (3 - len(fraction)))
    return ((hours * 60 + minutes) * 60 + seconds) * 1000 + millis


def _ddmmyy(text: str, *, month_first: bool = False) -> tuple[int, int, int] | None:
    """``ddmmyy`` (``mmddyy`` for Trimble GGK/PJK) -> (yy, month, day)."""
    if not text:
        return None
    if len(text) != 6 or not text.isdigit():
        raise NmeaFieldError(f"bad date: {text!r}")
    first, second, year = int(text[0:2]), int(text[2:4]), int(text[4:6])
    month, day = (first, second) if month_first else (second, first)
    if not (1 <= month <= 12 and 1 <= day <= 31):
        raise NmeaFieldError(f"bad date: {text!r}")
    return (year, month, day)


@functools.lru_cache(maxsize=16)
def _angle(value: str, hemisphere: str, negative: str, positive: str) -> float | None:
    """``dddmm.mmmm`` + hemisphere letter -> signed decimal degrees (cached: GGA and RMC of
    a cycle carry the same position)."""
    if not value or not hemisphere:
        return None
    if hemisphere not in (positive, negative):
        raise NmeaFieldError(f"bad hemisphere: {hemisphere!r}")
    dot = value.find(".")
    try:
        if dot < 0:
            whole, minutes_fraction = int(value), 0.0
        else:
            whole, minutes_fraction = int(value[:dot] or "0"), float(value[dot:])
    except ValueError:
        raise NmeaFieldError(f"bad angle: {value!r}") from None
    if whole < 0:
        raise NmeaFieldError(f"bad angle: {value!r}")
    # total minutes first, then one multiplication: gpsd's order of operations, so that the
    # 9th decimal printed rounds the same way (gpsd's "fuzzy arithmetic" regression cases)
    degrees = ((whole // 100) * 60 + whole % 100 + minutes_fraction) * (1.0 / 60.0)
    return -degrees if hemisphere == negative else degrees


def _gga(talker: str, f: list[str]) -> NmeaPosition:
    _pad(f, 15)
    quality = _int(f[6])
    return NmeaPosition(
        "GGA",
        talker,
        _tod_ms(f[1]),
        None,
        quality is not None and quality > 0,
        _angle(f[2], f[3], "S", "N"),
        _angle(f[4], f[5], "W", "E"),
        _GGA_STATUS.get(quality, FixStatus.UNKNOWN) if quality is not None else FixStatus.UNKNOWN,
        _float(f[9]),
        None,
        _float(f[11]),
        _int(f[7]),
        _dop(f[8]),
    )


def _rmc(talker: str, f: list[str]) -> NmeaPosition:
    _pad(f, 14)
    valid = f[2] == "A" or f[2] == "D"
    mode = f[12][:1]
    if mode:
        status = _FAA_STATUS.get(mode, FixStatus.AUTONOMOUS)
    else:
        status = FixStatus.DGPS if f[2] == "D" else FixStatus.AUTONOMOUS
    speed_kn = _float(f[7])
    return NmeaPosition(
        "RMC",
        talker,
        _tod_ms(f[1]),
        _ddmmyy(f[9]),
        valid,
        _angle(f[3], f[4], "S", "N"),
        _angle(f[5], f[6], "W", "E"),
        status if valid else FixStatus.UNKNOWN,
        speed_mps=None if speed_kn is None else speed_kn * KNOT_MPS,
        track_deg=_float(f[8]),
        magvar_deg=_magvar(f[10], f[11]),
    )


def _magvar(value: str, direction: str) -> float | None:
    """RMC magnetic variation, + east; None when absent or a zero placeholder."""
    magvar = _float(value)
    if magvar is None or abs(magvar) <= MAGVAR_UNKNOWN_DEG:
        return None
    sign = {"E": 1.0, "W": -1.0}.get(direction[:1])
    return None if sign is None else sign * magvar  # gpsd: no direction, no variation


def _pgrmz(f: list[str]) -> NmeaAltitude:
    _pad(f, 4)
    altitude_ft = _float(f[1]) if f[2] == "f" else None
    nav_mode = _int(f[3])
    return NmeaAltitude(
        None if altitude_ft is None else altitude_ft * FOOT_M,
        nav_mode if nav_mode in (1, 2, 3) else None,
    )


def _gll(talker: str, f: list[str]) -> NmeaPosition:
    _pad(f, 8)
    mode = f[7][:1]
    valid = f[6] == "A" and mode != "N"
    status = _FAA_STATUS.get(mode, FixStatus.AUTONOMOUS) if mode else FixStatus.AUTONOMOUS
    return NmeaPosition(
        "GLL",
        talker,
        _tod_ms(f[5]),
        None,
        valid,
        _angle(f[1], f[2], "S", "N"),
        _angle(f[3], f[4], "W", "E"),
        status if valid else FixStatus.UNKNOWN,
    )


def _gns(talker: str, f: list[str]) -> NmeaPosition:
    _pad(f, 14)
    mode = f[6][:1]
    valid = mode not in {"", "N"} and f[13] not in ("U", "V")
    return NmeaPosition(
        "GNS",
        talker,
        _tod_ms(f[1]),
        None,
        valid,
        _angle(f[2], f[3], "S", "N"),
        _angle(f[4], f[5], "W", "E"),
        _FAA_STATUS.get(mode, FixStatus.AUTONOMOUS) if valid else FixStatus.UNKNOWN,
        _float(f[9]),
        None,
        _float(f[10]),
        _int(f[7]),
        _dop(f[8]),
    )


def _trimble_height(text: str) -> tuple[float | None, float | None]:
    """GGK/PJK height field -> (height above ellipsoid, height above geoid), metres."""
    if not text:
        return None, None
    prefix = text[:3]
    if prefix == "EHT":
        return _float(text[3:]), None
    if prefix == "GHT":
        return None, _float(text[3:])
    return _float(text), None  # no prefix: ellipsoidal, as Trimble documents


def _ggk(f: list[str]) -> NmeaPosition:
    _pad(f, 13)
    quality = _int(f[8])
    hae_m, msl_m = _trimble_height(f[11])
    return NmeaPosition(
        "GGK",
        "P",
        _tod_ms(f[2]),
        _ddmmyy(f[3], month_first=True),
        quality is not None and quality > 0,
        _angle(f[4], f[5], "S", "N"),
        _angle(f[6], f[7], "W", "E"),
        _GGK_STATUS.get(quality, FixStatus.UNKNOWN) if quality is not None else FixStatus.UNKNOWN,
        alt_msl_m=msl_m,
        alt_hae_m=hae_m,
        satellites_used=_int(f[9]),
    )


def _pjk(f: list[str]) -> NmeaGrid:
    _pad(f, 13)
    quality = _int(f[8])
    hae_m, msl_m = _trimble_height(f[11])
    return NmeaGrid(
        _tod_ms(f[2]),
        _ddmmyy(f[3], month_first=True),
        _float(f[4]),
        _float(f[6]),
        _GGK_STATUS.get(quality, FixStatus.UNKNOWN) if quality is not None else FixStatus.UNKNOWN,
        _int(f[9]),
        hae_m if hae_m is not None else msl_m,
    )


def _gsa(talker: str, f: list[str]) -> NmeaGsa | None:
    n = len(f)
    if n < 18:
        return None
    if n > 19:  # receivers with more than 12 PRN fields: DOPs are the last three
        prn_fields, dop_fields, system = f[3 : n - 3], f[n - 3 : n], ""
    else:
        prn_fields, dop_fields, system = f[3:15], f[15:18], f[18] if n == 19 else ""
    nav_mode = _int(f[2]) if f[2] != "E" else None
    try:
        prns = tuple([prn for prn in map(int, filter(None, prn_fields)) if prn > 0])
    except ValueError:
        raise NmeaFieldError(f"bad PRN in {prn_fields!r}") from None
    return NmeaGsa(
        talker,
        nav_mode,
        prns,
        _dop(dop_fields[0]),
        _dop(dop_fields[1]),
        _dop(dop_fields[2]),
        _int(system),
    )


def _gsv(talker: str, f: list[str]) -> NmeaGsv:
    n = len(f)
    if n < 4 or n % 4 not in (0, 1):
        raise NmeaFieldError(f"GSV with {n} fields")
    msg_count = _int(f[1])
    msg_num = _int(f[2])
    if msg_count is None or msg_num is None or msg_num < 1:
        raise NmeaFieldError("GSV without part numbers")
    signal_id = _int(f[n - 1]) if n % 4 == 1 else None
    end = n - 1 if n % 4 == 1 else n
    satellites = []
    for i in range(4, end - 3, 4):
        prn = _int(f[i])
        if prn is None or prn < 1:
            continue
        satellites.append(SatelliteView(prn, _float(f[i + 1]), _float(f[i + 2]), _float(f[i + 3])))
    return NmeaGsv(talker, msg_count, msg_num, _int(f[3]), tuple(satellites), signal_id)


def _gst(f: list[str]) -> NmeaGst:
    _pad(f, 9)
    return NmeaGst(
        _tod_ms(f[1]),
        _float(f[2]),
        _float(f[3]),
        _float(f[4]),
        _float(f[5]),
        _float(f[6]),
        _float(f[7]),
        _float(f[8]),
    )


def _zda(f: list[str]) -> NmeaZda:
    _pad(f, 7)
    day, month, year = _int(f[2]), _int(f[3]), _int(f[4])
    date = None
    if day is not None and month is not None and year is not None:
        if not (1 <= month <= 12 and 1 <= day <= 31):
            raise NmeaFieldError(f"bad ZDA date {year}-{month}-{day}")
        date = (year, month, day)
    return NmeaZda(_tod_ms(f[1]), date)


def _vtg(f: list[str]) -> NmeaVtg:
    _pad(f, 10)
    if f[2] != "T" and f[2] != "":  # pre-NMEA-2.3 layout without unit letters
        speed_kn = _float(f[3])
        return NmeaVtg(_float(f[1]), None if speed_kn is None else speed_kn * KNOT_MPS, True)
    mode = f[9][:1]
    speed_kn = _float(f[5])
    speed: float | None
    if speed_kn is not None:
        speed = speed_kn * KNOT_MPS
    else:
        speed_kmh = _float(f[7])
        speed = None if speed_kmh is None else speed_kmh * KMH_MPS
    return NmeaVtg(_float(f[1]), speed, mode not in ("N", "E"))


_STANDARD: dict[str, Callable[[str, list[str]], NmeaPosition]] = {
    "GGA": _gga,
    "RMC": _rmc,
    "GLL": _gll,
    "GNS": _gns,
}
_UNTAGGED: dict[str, Callable[[str, list[str]], NmeaGsa | NmeaGsv | None]] = {
    "GSA": _gsa,
    "GSV": _gsv,
}
_SIMPLE: dict[str, Callable[[list[str]], NmeaGst | NmeaZda | NmeaVtg]] = {
    "GST": _gst,
    "ZDA": _zda,
    "VTG": _vtg,
}


def parse_sentence(payload: bytes) -> NmeaRecord | None:
    """Decode the text between ``$`` and ``*`` of one sentence.

    Returns ``None`` for sentence types this module does not decode; raises
    :class:`NmeaFieldError` for a malformed sentence of a decoded type.
    """
    try:
        text = payload.decode("ascii")
    except UnicodeDecodeError:
        raise NmeaFieldError("non-ASCII sentence") from None
    fields = text.split(",")
    address = fields[0]
    if address[:1] == "P":
        if address == "PGRMZ":
            return _pgrmz(fields)
        if address == "PTNL" and len(fields) > 1:
            if fields[1] == "GGK":
                return _ggk(fields)
            if fields[1] == "PJK":
                return _pjk(fields)
        return None
    if len(address) != 5:
        return None
    kind = address[2:]
    talker = address[:2]
    position = _STANDARD.get(kind)
    if position is not None:
        return position(talker, fields)
    untagged = _UNTAGGED.get(kind)
    if untagged is not None:
        return untagged(talker, fields)
    simple = _SIMPLE.get(kind)
    if simple is not None:
        return simple(fields)
    return None


def sentence_address(payload: bytes) -> str:
    """The address of a sentence: ``GPGGA``, or ``PTNL,GGK`` for Trimble proprietary."""
    comma = payload.find(b",")
    address = payload[:comma] if comma >= 0 else payload
    if address == b"PTNL" and comma >= 0:
        second = payload.find(b",", comma + 1)
        return payload[: second if second >= 0 else len(payload)].decode("ascii", "replace")
    return address.decode("ascii", "replace")
