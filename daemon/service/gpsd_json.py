"""gpsd's JSON report objects: building them from epochs and writing them as gpsd does.

:func:`dumps` writes compact JSON with ``class`` first, then gpsd's member order for the
classes gpsd defines, floats in gpsd's fixed formats (``%.9f`` for lat/lon, ``%.4f`` for
altitudes, ...), and leaves out every member whose value is ``None``, NaN or infinite (gpsd never
sends ``null``). The builders (:func:`tpv_object`, :func:`sky_object`, :func:`gst_object`, ...)
return plain dicts for :func:`dumps`.

Error estimates in TPV
----------------------
For a receiver's own fix (no ``uncertainty`` given) gpsd's rules are followed: gpsd does *not*
take epx/epy/epv from NMEA GST (its regression output shows GST only in the GST object); it
computes ``eph = hdop * 19 m``, ``epv = vdop * 23 m`` (3D only) and ``sep = pdop * 19 m``, with
4.75/5.75/4.75 m under DGPS. ``epx``/``epy`` need xdop/ydop, which :class:`Dops` does not hold,
so they are left out, as gpsd does for receivers that do not report them.

For the filter's smoothed fix the caller passes a :class:`FixUncertainty` (1-sigma per axis and
the east/north covariance). Then, all at 95 % confidence: ``epx = 1.96 sigma_e``,
``epy = 1.96 sigma_n``, ``epv = 1.96 sigma_u``, ``eph`` is the radius of the circle that holds
95 % of the horizontal bivariate normal and ``sep`` the radius of the 95 % sphere
(:mod:`markovgps.core.confidence`; up is taken as uncorrelated with east/north). With the
filter's velocity covariance, ``eps`` is the radius of the 95 % circle of the horizontal
velocity error (which bounds the speed error) and ``epc = 1.96 sigma_vu``.
:func:`gst_from_uncertainty` gives the same covariance as a GST object (1-sigma values).

The MARKOVGPS extension class
-----------------------------
``{"class":"MARKOVGPS",...}`` carries what gpsd has no member for, once per filtered epoch
(:func:`markovgps_object`). Members, in this order, each only when known:

========= ======= ==========================================================================
device    string  source device path
time      string  epoch time, ISO-8601 UTC with milliseconds
mode      int     the receiver's own fix mode (gpsd numbering)
rawLat    real    the receiver's latitude, deg (%.9f)
rawLon    real    the receiver's longitude, deg (%.9f)
rawAlt    real    the receiver's height above the ellipsoid, m (%.4f)
errE      real    estimated correlated (Gauss-Markov) receiver error, east, m (%.3f)
errN      real    the same, north, m
errU      real    the same, up, m
sigE      real    1-sigma of the filtered position, east, m (%.3f)
sigN      real    the same, north
sigU      real    the same, up
innovE    real    innovation (measurement minus prediction), east, m (%.3f)
innovN    real    the same, north
innovU    real    the same, up
nis       real    normalised innovation squared of this epoch (%.3f)
gated     bool    this epoch's measurement was rejected by the innovation gate
nGated    int     epochs rejected by the gate since start
nEpochs   int     epochs seen by the filter since start
nDownwt   int     robust filter: measurement rows down-weighted (Huber) since start
nReject   int     robust filter: measurement rows rejected since start
nErrRst   int     robust filter: model breaks that restarted the error state
nReinit   int     robust filter: model breaks that re-initialised the position from the fixes
nTimeRej  int     robust filter: epochs held because their time tag jumped unconfirmed
nUnconf   int     robust filter: epochs served without a position because their estimate
                  rested on one fix that no other had confirmed (a start, a jump after a gap)
nStill    int     robust filter: intervals taken as standing still (zero-velocity steps)
nVelAside int     robust filter: epochs whose velocity was set aside as the receiver's own fix
                  difference, not a Doppler velocity (core/velocity_source.py)
========= ======= ==========================================================================

libgps (C), Python's ``gps`` module, gpspipe, cgps and gpsdclient skip classes they do not
know; gpsd-client-async 2.0 raises on any class it does not model (GST included), so the server
lets a client turn the extension off with ``?WATCH={"markovgps":false}`` (gpsd ignores unknown
WATCH members, so the request stays valid for gpsd too).
"""

from __future__ import annotations

import functools
import json
import json.encoder
import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from typing import cast

from markovgps.core.confidence import circle_radius_m, principal_variances_en, sphere_radius_m
from markovgps.core.dop import geometry_dops
from markovgps.daemon.tracking.fix import FilterReport, FixUncertainty
from markovgps.drivers.epoch import Dops, Epoch, FixMode, FixStatus, ReceiverSigmas, track_deg
from markovgps.drivers.sky import Satellite, Sky

PROTO_MAJOR = 3
PROTO_MINOR = 15  # what gpsd 3.25/3.26 advertise; the widest-compatible value
Z95_1D = 1.959963984540054  # two-sided 95 % quantile of the standard normal

# gpsd's DOP x UERE error model (m): (horizontal per axis, vertical, spherical/eph)
_UERE_AUTONOMOUS = (15.0, 23.0, 19.0)
_UERE_DGPS = (3.75, 5.75, 4.75)

# ---------------------------------------------------------------------------------------------
# member order and float formats (decimals) per class, as gpsd prints them

_TPV_ORDER = (  # noqa: SIM905
    "class device status mode time leapseconds ept lat lon altHAE altMSL alt epx epy epv "
    "track magtrack magvar speed climb epd eps epc ecefx ecefy ecefz ecefvx ecefvy "
    "ecefvz ecefpAcc ecefvAcc errEllOr errEllMaj errEllMin relN relE relD relH relL velN "
    "velE velD geoidSep eph sep datum depth dgpsAge dgpsSta dgpsRatio ant antPwr jam "
    "clockbias clockdrift wanglem wangler wanglet wspeedr wspeedt temp wtemp"
).split()
_TPV_DECIMALS = {
    "ept": 3, "lat": 9, "lon": 9, "altHAE": 4, "altMSL": 4, "alt": 4, "epx": 3, "epy": 3,
    "epv": 3, "track": 4, "magtrack": 4, "magvar": 1, "speed": 3, "climb": 3, "epd": 4,
    "eps": 2, "epc": 2, "ecefx": 4, "ecefy": 4, "ecefz": 4, "ecefvx": 2, "ecefvy": 2,
    "ecefvz": 2, "ecefpAcc": 4, "ecefvAcc": 4, "errEllOr": 2, "errEllMaj": 3, "errEllMin": 3,
    "relN": 3, "relE": 3, "relD": 3, "relH": 3, "relL": 3, "velN": 3, "velE": 3, "velD": 3,
    "geoidSep": 3, "eph": 3, "sep": 3, "depth": 3, "dgpsAge": 1, "dgpsRatio": 3,
    "wanglem": 1, "wangler": 1, "wanglet": 1, "wspeedr": 1, "wspeedt": 1, "temp": 3,
    "wtemp": 3,
}  # fmt: skip
_SKY_ORDER = "class device time gdop hdop pdop tdop xdop ydop vdop nSat uSat satellites".split()  # noqa: SIM905
_DOP_DECIMALS = dict.fromkeys(("gdop", "hdop", "pdop", "tdop", "xdop", "ydop", "vdop"), 2)
_SAT_ORDER = "PRN gnssid svid sigid freqid az el pr prRate prRes qual ss used health".split()  # noqa: SIM905
_SAT_DECIMALS = {"az": 1, "el": 1, "pr": 3, "prRate": 1, "prRes": 1, "ss": 1}
_GST_ORDER = "class device time rms major minor orient lat lon alt ve vn vu".split()  # noqa: SIM905
_GST_DECIMALS = dict.fromkeys(_GST_ORDER[3:], 3)
_DEVICE_ORDER = (  # noqa: SIM905
    "class path driver sernum subtype subtype1 readonly activated flags native bps "
    "parity stopbits cycle mincycle"
).split()
_DEVICE_DECIMALS = {"cycle": 2, "mincycle": 2}
_WATCH_ORDER = "class enable json nmea raw scaled timing split24 pps device".split()  # noqa: SIM905
_EXT_ORDER = (  # noqa: SIM905
    "class device time mode rawLat rawLon rawAlt errE errN errU sigE sigN sigU innovE "
    "innovN innovU nis gated nGated nEpochs nDownwt nReject nErrRst nReinit nTimeRej nUnconf "
    "nStill nVelAside"
).split()
_EXT_DECIMALS = {"rawLat": 9, "rawLon": 9, "rawAlt": 4} | dict.fromkeys(_EXT_ORDER[7:17], 3)

# class -> (member order, decimals per float member)
_LAYOUT: dict[str, tuple[Sequence[str], Mapping[str, int]]] = {
    "TPV": (_TPV_ORDER, _TPV_DECIMALS),
    "SKY": (_SKY_ORDER, _DOP_DECIMALS),
    "GST": (_GST_ORDER, _GST_DECIMALS),
    "DEVICE": (_DEVICE_ORDER, _DEVICE_DECIMALS),
    "WATCH": (_WATCH_ORDER, {}),
    "VERSION": (["class", "release", "rev", "proto_major", "proto_minor", "remote"], {}),
    "DEVICES": (["class", "devices", "remote"], {}),
    "POLL": (["class", "time", "active", "tpv", "gst", "sky"], {}),
    "ERROR": (["class", "message"], {}),
    "MARKOVGPS": (_EXT_ORDER, _EXT_DECIMALS),
}
_SATELLITE_LAYOUT: tuple[Sequence[str], Mapping[str, int]] = (_SAT_ORDER, _SAT_DECIMALS)
# gpsd forces these to "0.000" rather than "-0.000"
_NO_NEGATIVE_ZERO = frozenset(("climb", "velN", "velE", "velD", "ecefvx", "ecefvy", "ecefvz"))


# ---------------------------------------------------------------------------------------------
# encoder


@dataclass(frozen=True, slots=True)
class _Layout:
    """How one class is written: member rank (position in gpsd's order), float formats."""

    rank: Mapping[str, int]
    float_format: Mapping[str, str]  # member -> format spec such as ".9f"
    # member names in insertion order -> the members in gpsd's order, each as (name,
    # '"name":', float format or None): a class's objects are built alike, so one look-up
    plans: dict[tuple[str, ...], list[tuple[str, str, str | None]]] = field(
        default_factory=dict, compare=False
    )


def _layout(order: Sequence[str], decimals: Mapping[str, int]) -> _Layout:
    return _Layout(
        rank={name: i for i, name in enumerate(("class", *order))},
        float_format={name: f".{d}f" for name, d in decimals.items()},
    )


_LAYOUTS = {cls: _layout(order, decimals) for cls, (order, decimals) in _LAYOUT.items()}
_SATELLITE = _layout(*_SATELLITE_LAYOUT)
_UNKNOWN = _layout((), {})
_encode_string = json.encoder.encode_basestring_ascii
_KEY_CACHE: dict[str, str] = {}
_LAST_RANK = 1 << 30  # members a layout does not know keep their order, after the known ones


def _is_absent(value: object) -> bool:
    return value is None or (isinstance(value, float) and not math.isfinite(value))


def _key(name: str) -> str:
    key = _KEY_CACHE.get(name)
    if key is None:
        key = _KEY_CACHE[name] = _encode_string(name) + ":"
    return key


def _encode_value(value: object, spec: str | None, name: str, out: list[str]) -> None:
    if isinstance(value, bool):
        out.append("true" if value else "false")
    elif isinstance(value, int) and spec is None:
        out.append(str(int(value)))
    elif isinstance(value, (int, float)):
        if spec is None:
            out.append(repr(value))
        else:
            text = format(float(value), spec)
            if text[0] == "-" and name in _NO_NEGATIVE_ZERO and float(text) == 0.0:
                text = text[1:]
            out.append(text)
    elif isinstance(value, str):
        out.append(_encode_string(value))
    elif isinstance(value, Mapping):
        _encode_object(value, out, None)
    elif isinstance(value, Iterable):
        layout = _SATELLITE if name == "satellites" else None
        out.append("[")
        first = True
        for item in value:
            if _is_absent(item):
                continue
            if not first:
                out.append(",")
            first = False
            if isinstance(item, Mapping):
                _encode_object(item, out, layout)
            else:
                _encode_value(item, None, "", out)
        out.append("]")
    else:
        raise TypeError(f"cannot encode {type(value).__name__} as gpsd JSON")


_MAX_PLANS = 64  # per layout (objects with other members than usual still encode, unplanned)


def _plan(layout: _Layout, names: tuple[str, ...]) -> list[tuple[str, str, str | None]]:
    rank = layout.rank
    float_format = layout.float_format
    plan = [
        (name, _key(name), float_format.get(name))
        for name in sorted(names, key=lambda n: rank.get(n, _LAST_RANK))
    ]
    if len(layout.plans) < _MAX_PLANS:
        layout.plans[names] = plan
    return plan


def _encode_object(obj: Mapping[str, object], out: list[str], layout: _Layout | None) -> None:
    if layout is None:
        cls = obj.get("class")
        layout = _LAYOUTS.get(cls, _UNKNOWN) if isinstance(cls, str) else _UNKNOWN
    names = tuple(obj)
    plan = layout.plans.get(names) or _plan(layout, names)
    out.append("{")
    first = True
    for name, key, spec in plan:
        value = obj[name]
        kind = type(value)
        # the common cases inline (exact types: bool, enums and float subclasses go below)
        if kind is float:
            if value - value != 0.0:  # type: ignore[operator]  # NaN or infinite: absent
                continue
            if spec is None:
                text = repr(value)
            else:
                text = format(value, spec)
                if text[0] == "-" and name in _NO_NEGATIVE_ZERO and float(text) == 0.0:
                    text = text[1:]
        elif kind is str:
            text = _encode_string(cast(str, value))
        elif kind is int and spec is None:
            text = str(value)
        elif value is None:
            continue
        else:
            if _is_absent(value):
                continue
            parts: list[str] = []
            _encode_value(value, spec, name, parts)
            text = "".join(parts)
        if first:
            first = False
        else:
            out.append(",")
        out.append(key)
        out.append(text)
    out.append("}")


def dumps(obj: Mapping[str, object]) -> str:
    """Compact gpsd JSON for one object, without the line ending.

    ``class`` comes first, then gpsd's member order for its classes (members gpsd does not
    define follow in insertion order), floats in gpsd's fixed formats (members without one use
    Python's shortest repr), and members that are ``None``, NaN or infinite are left out.
    Nested objects (DEVICE in DEVICES, TPV in POLL, satellites in SKY) follow the same rules.
    """
    out: list[str] = []
    _encode_object(obj, out, None)
    return "".join(out)


def encode_line(obj: Mapping[str, object]) -> bytes:
    """:func:`dumps` as ASCII bytes with gpsd's CR LF line ending."""
    return (dumps(obj) + "\r\n").encode("ascii")


# ---------------------------------------------------------------------------------------------
# values


def iso8601_ms(time_s: float) -> str:
    """POSIX seconds as ``YYYY-MM-DDTHH:MM:SS.sssZ``, rounded to the nearest millisecond."""
    total_ms = math.floor(time_s * 1000.0 + 0.5)
    seconds, ms = divmod(total_ms, 1000)
    return f"{_whole_second(seconds)}.{ms:03d}Z"


@functools.lru_cache(maxsize=8)
def _whole_second(seconds: int) -> str:
    """``YYYY-MM-DDTHH:MM:SS`` of POSIX ``seconds`` (cached: an epoch's reports, and the
    epochs of one second, share it)."""
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(seconds))


# ---------------------------------------------------------------------------------------------
# builders


def _time_member(time_s: float | None) -> str | None:
    return iso8601_ms(time_s) if time_s is not None and time_s > 0 else None


def tpv_object(
    epoch: Epoch,
    *,
    device: str | None = None,
    uncertainty: FixUncertainty | None = None,
    status: FixStatus | None = None,
    leap_s: int | None = None,
    ept_s: float | None = None,
    magvar_deg: float | None = None,
) -> dict[str, object]:
    """A gpsd TPV for ``epoch``.

    Parameters
    ----------
    epoch
        The fix. For the smoothed fix pass an epoch whose position/velocity members are the
        filter's (``dataclasses.replace``) together with ``uncertainty``.
    device
        Device path to report instead of ``epoch.device`` (``""`` leaves ``device`` out).
    uncertainty
        The filter's covariance; when given, the ep* members are derived from it (module
        docstring), otherwise from DOPs with gpsd's constants.
    status
        Overrides ``epoch.status`` (e.g. ``FixStatus.SIMULATED`` for a replayed source).
    leap_s
        GPS-UTC leap seconds when known to be valid.
    ept_s
        Time error estimate (s); gpsd's 0.005 s when ``None`` and a time is present.
    magvar_deg
        Magnetic variation (deg, + east) for a receiver that gave none (gpsd's model,
        :mod:`.magnetic`); the receiver's own ``epoch.magvar_deg`` goes first.
    """
    mode = int(epoch.mode)
    fix_status = int(epoch.status if status is None else status)
    path = epoch.device if device is None else device
    time_text = _time_member(epoch.time_s)
    tpv: dict[str, object] = {
        "class": "TPV",
        "device": path or None,
        "status": fix_status if fix_status >= 2 else None,
        "mode": mode,
        "time": time_text,
    }
    if time_text is not None:
        tpv["leapseconds"] = leap_s
        tpv["ept"] = 0.005 if ept_s is None else ept_s
    if mode < FixMode.FIX_2D:
        return tpv

    alt_hae, alt_msl, geoid = epoch.heights_m()
    vel = epoch.vel_enu_mps
    speed, track, climb = epoch.speed_mps, epoch.track_deg, epoch.climb_mps
    if vel is not None:
        if speed is None:
            speed = math.hypot(vel[0], vel[1])
        if track is None:
            track = track_deg(vel[0], vel[1])
        if climb is None:
            climb = vel[2]
    is_3d = mode >= FixMode.FIX_3D
    tpv.update(
        lat=epoch.lat_deg,
        lon=epoch.lon_deg,
        altHAE=alt_hae,
        altMSL=alt_msl,
        alt=alt_msl if alt_msl is not None else alt_hae,
    )
    tpv.update(_error_members(epoch, uncertainty, fix_status, is_3d))
    magvar = epoch.magvar_deg if epoch.magvar_deg is not None else magvar_deg
    magtrack = None if magvar is None or track is None else (track + magvar) % 360.0  # as gpsd
    tpv.update(track=track, magtrack=magtrack, magvar=magvar, speed=speed)
    if is_3d:
        tpv["climb"] = climb
        if vel is not None:
            tpv.update(velN=vel[1], velE=vel[0], velD=-vel[2])
        tpv["geoidSep"] = geoid
    return tpv


def _error_members(
    epoch: Epoch, uncertainty: FixUncertainty | None, fix_status: int, is_3d: bool
) -> dict[str, float | None]:
    """epx/epy/epv/eph/sep (m, 95 %) from the filter covariance or from gpsd's DOP model."""
    if uncertainty is not None:
        var_major, var_minor = uncertainty.horizontal_principal_variances_m2()
        sigma_u = uncertainty.sigma_u_m if is_3d else None
        members: dict[str, float | None] = {
            "epx": Z95_1D * uncertainty.sigma_e_m,
            "epy": Z95_1D * uncertainty.sigma_n_m,
            "epv": None if sigma_u is None else Z95_1D * sigma_u,
            "eph": circle_radius_m(var_major, var_minor),
            "sep": None if sigma_u is None else sphere_radius_m((var_major, var_minor, sigma_u**2)),
        }
        vel = uncertainty.sigma_vel_enu_mps
        if vel is not None:
            major, minor = principal_variances_en(vel[0] ** 2, vel[1] ** 2,
                                                  uncertainty.cov_vel_en_m2ps2)  # fmt: skip
            members["eps"] = circle_radius_m(major, minor)
            members["epc"] = Z95_1D * vel[2] if is_3d and vel[2] is not None else None
        return members
    dops = epoch.dops or Dops()
    _, uere_v, uere_p = _UERE_DGPS if fix_status == FixStatus.DGPS else _UERE_AUTONOMOUS
    return {
        "epv": dops.vdop * uere_v if is_3d and dops.vdop is not None else None,
        "eph": dops.hdop * uere_p if dops.hdop is not None else None,
        "sep": dops.pdop * uere_p if dops.pdop is not None else None,
    }


def tpv_no_fix(
    device: str, *, time_s: float | None = None, mode: FixMode = FixMode.NO_FIX
) -> dict[str, object]:
    """A TPV that says there is no fix (device lost, watchdog): ``mode`` 1 (or 0)."""
    return {
        "class": "TPV",
        "device": device or None,
        "mode": int(mode),
        "time": _time_member(time_s),
    }


def gst_object(
    sigmas: ReceiverSigmas, *, device: str | None = None, time_s: float | None = None
) -> dict[str, object] | None:
    """A GST from the receiver's 1-sigma statistics, or ``None`` when it holds no number."""
    gst: dict[str, object] = {
        "class": "GST",
        "device": device or None,
        "time": _time_member(time_s),
        "rms": sigmas.rms_m,
        "major": sigmas.major_m,
        "minor": sigmas.minor_m,
        "orient": sigmas.orient_deg,
        "lat": sigmas.lat_m,
        "lon": sigmas.lon_m,
        "alt": sigmas.alt_m,
    }
    if all(_is_absent(gst[k]) for k in _GST_ORDER[3:10]):
        return None
    return gst


def uncertainty_from_sigmas(sigmas: ReceiverSigmas) -> FixUncertainty | None:
    """The receiver's GST as a :class:`FixUncertainty`: east = ``lon``, north = ``lat``,
    up = ``alt`` (1-sigma, m); None without both horizontal sigmas.

    The east-north covariance comes from the error ellipse when it is given: with the major
    axis at ``orient`` (theta, from north towards east), ``cov_en = (major^2 - minor^2)
    sin(theta) cos(theta)``, bounded by ``sigma_e sigma_n`` so that the 2x2 stays positive
    semi-definite when the receiver's figures disagree.
    """
    sigma_e_m, sigma_n_m = sigmas.lon_m, sigmas.lat_m
    if sigma_e_m is None or sigma_n_m is None:
        return None
    cov_en_m2 = 0.0
    major_m, minor_m, orient_deg = sigmas.major_m, sigmas.minor_m, sigmas.orient_deg
    if major_m is not None and minor_m is not None and orient_deg is not None:
        theta = math.radians(orient_deg)
        cov = (major_m**2 - minor_m**2) * math.sin(theta) * math.cos(theta)
        bound = sigma_e_m * sigma_n_m
        cov_en_m2 = min(max(cov, -bound), bound)
    return FixUncertainty(
        sigma_e_m=sigma_e_m, sigma_n_m=sigma_n_m, sigma_u_m=sigmas.alt_m, cov_en_m2=cov_en_m2
    )


def gst_from_uncertainty(
    uncertainty: FixUncertainty, *, device: str | None = None, time_s: float | None = None
) -> dict[str, object]:
    """A GST (1-sigma, m; orientation of the major axis in degrees from true north)."""
    var_major, var_minor = uncertainty.horizontal_principal_variances_m2()
    var_e, var_n = uncertainty.sigma_e_m**2, uncertainty.sigma_n_m**2
    # Angle of the major axis from north towards east: 0.5 * atan2(2 cov, var_n - var_e).
    orient_deg = math.degrees(0.5 * math.atan2(2.0 * uncertainty.cov_en_m2, var_n - var_e))
    return {
        "class": "GST",
        "device": device or None,
        "time": _time_member(time_s),
        "major": math.sqrt(var_major),
        "minor": math.sqrt(var_minor),
        "orient": orient_deg % 180.0,
        "lat": uncertainty.sigma_n_m,
        "lon": uncertainty.sigma_e_m,
        "alt": uncertainty.sigma_u_m,
    }


# gpsd's PRN = svid + offset per constellation (gnssid): GPS 0, SBAS -87, Galileo 300,
# BeiDou 400, QZSS 192, GLONASS 64 (as its regression output shows); NavIC unverified.
_PRN_OFFSET = {0: 0, 1: -87, 2: 300, 3: 400, 5: 192, 6: 64, 7: 0}  # NavIC: as received


def _gnss_svid(gnss: str, prn: int) -> tuple[int, int, int] | None:
    """(gnssid, svid, gpsd's PRN) of a satellite numbered ``prn`` under talker ``gnss``."""
    ids: tuple[int, int] | None = None
    if gnss == "GL":
        ids = (6, prn - 64) if prn > 64 else (6, prn)
    elif gnss == "GA":
        ids = (2, prn - 300) if prn > 300 else (2, prn)
    elif gnss in ("GB", "BD"):
        ids = (3, prn - 400) if prn > 400 else (3, prn - 200) if prn > 200 else (3, prn)
    elif gnss in ("GQ", "QZ"):
        ids = (5, prn - 192) if prn > 192 else (5, prn)
    elif gnss == "GI":
        ids = (7, prn)
    elif 120 <= prn <= 158:  # SBAS given by its own number: gpsd keeps it as the PRN
        return 1, prn, prn
    else:  # GP, GN and binary protocols: NMEA's shared numbering
        for low, high, gnssid in ((1, 32, 0), (33, 64, 1), (65, 96, 6), (193, 202, 5),
                                  (301, 336, 2), (401, 463, 3)):  # fmt: skip
            if low <= prn <= high:
                ids = gnssid, prn - _PRN_OFFSET[gnssid]
                break
    if ids is None or ids[1] <= 0:
        return None
    return ids[0], ids[1], ids[1] + _PRN_OFFSET[ids[0]]


def satellite_object(sat: Satellite) -> dict[str, object]:
    """gpsd's satellite object (no class): gpsd's PRN numbering, gnssid/svid, presence rules."""
    ids = _gnss_svid(sat.gnss, sat.prn)
    az, el = sat.azimuth_deg, sat.elevation_deg
    return {
        "PRN": sat.prn if ids is None else ids[2],
        "gnssid": None if ids is None else ids[0],
        "svid": None if ids is None else ids[1],
        "az": az if az is not None and abs(az) < 360.0 else None,
        "el": el if el is not None and abs(el) <= 90.0 else None,
        "ss": sat.snr_dbhz,
        "used": sat.used,
    }


def sky_object(sky: Sky) -> dict[str, object] | None:
    """A SKY, or ``None`` when nothing but the header would be sent (gpsd sends none then).

    Without a satellite list but with ``satellites_used`` only ``uSat`` is sent, as gpsd does
    for GGA/GNS counts.
    """
    obj: dict[str, object] = {
        "class": "SKY",
        "device": sky.device or None,
        "time": _time_member(sky.time_s),
    }
    dops = sky.dops or Dops()
    geometry = geometry_dops([
        (s.azimuth_deg, s.elevation_deg)
        for s in sky.satellites
        if s.used and s.azimuth_deg is not None and s.elevation_deg is not None
        and 0.0 <= s.elevation_deg <= 90.0
    ])  # fmt: skip
    if geometry is not None:  # gpsd fills the DOPs the receiver did not give from the geometry
        obj.update(xdop=geometry.xdop, ydop=geometry.ydop)
        dops = Dops(
            hdop=geometry.hdop if dops.hdop is None else dops.hdop,
            vdop=geometry.vdop if dops.vdop is None else dops.vdop,
            pdop=geometry.pdop if dops.pdop is None else dops.pdop,
            tdop=geometry.tdop if dops.tdop is None else dops.tdop,
            gdop=geometry.gdop if dops.gdop is None else dops.gdop,
        )
    members = {"gdop": dops.gdop, "hdop": dops.hdop, "pdop": dops.pdop, "tdop": dops.tdop,
               "vdop": dops.vdop}  # fmt: skip
    obj.update({name: value for name, value in members.items() if value is not None})
    if sky.satellites:
        obj["nSat"] = len(sky.satellites)
        obj["uSat"] = sum(1 for s in sky.satellites if s.used)
        obj["satellites"] = [satellite_object(s) for s in sky.satellites]
    elif sky.satellites_used is not None:
        obj["uSat"] = sky.satellites_used
    if all(_is_absent(v) for k, v in obj.items() if k not in ("class", "device", "time")):
        return None
    return obj


@functools.cache
def release() -> str:
    """Our release string (the installed distribution's version)."""
    try:
        return metadata.version("markovgps")
    except metadata.PackageNotFoundError:
        return "0+unknown"


def version_object() -> dict[str, object]:
    """The VERSION banner: our release in ``release``/``rev``, gpsd protocol 3.15."""
    rel = release()
    return {
        "class": "VERSION",
        "release": rel,
        "rev": f"markovgps-{rel}",
        "proto_major": PROTO_MAJOR,
        "proto_minor": PROTO_MINOR,
    }


def device_object(
    path: str,
    *,
    driver: str | None = None,
    subtype: str | None = "",
    subtype1: str | None = None,
    activated_s: float | None = None,
    deactivated: bool = False,
    flags: int | None = 1,
    native: int | None = None,
    bps: int | None = None,
    parity: str | None = None,
    stopbits: int | None = 1,
    cycle_s: float | None = None,
    mincycle_s: float | None = None,
) -> dict[str, object]:
    """A DEVICE object.

    ``activated_s`` is the POSIX time the device was opened; ``deactivated=True`` gives gpsd's
    notice ``{"class":"DEVICE","path":...,"activated":0}`` and nothing else. ``flags`` 1 means
    GPS data seen. ``subtype`` defaults to ``""`` and ``stopbits`` to 1 because strict clients
    (gpsd-client-async 2.0 requires ``stopbits``) reject a DEVICE without them.
    ``mincycle_s`` defaults to ``cycle_s``: we never change the receiver's rate.
    """
    if deactivated:
        return {"class": "DEVICE", "path": path, "activated": 0}
    return {
        "class": "DEVICE",
        "path": path,
        "driver": driver,
        "subtype": subtype,
        "subtype1": subtype1,
        "activated": _time_member(activated_s),
        "flags": flags,
        "native": native,
        "bps": bps,
        "parity": parity,
        "stopbits": stopbits,
        "cycle": cycle_s,
        "mincycle": cycle_s if mincycle_s is None else mincycle_s,
    }


def devices_object(devices: Sequence[Mapping[str, object]]) -> dict[str, object]:
    """DEVICES listing ``devices`` (each a :func:`device_object`)."""
    return {"class": "DEVICES", "devices": list(devices)}


def watch_object(
    *,
    enable: bool,
    json: bool,
    nmea: bool,
    raw: int,
    scaled: bool = False,
    timing: bool = False,
    split24: bool = False,
    pps: bool = False,
    device: str | None = None,
) -> dict[str, object]:
    """The WATCH reply echoing a client's policy (``device`` only when set)."""
    return {
        "class": "WATCH",
        "enable": enable,
        "json": json,
        "nmea": nmea,
        "raw": raw,
        "scaled": scaled,
        "timing": timing,
        "split24": split24,
        "pps": pps,
        "device": device or None,
    }


def error_object(message: str) -> dict[str, object]:
    """``{"class":"ERROR","message":...}``."""
    return {"class": "ERROR", "message": message}


def poll_object(
    *,
    time_s: float,
    tpvs: Sequence[Mapping[str, object]],
    gsts: Sequence[Mapping[str, object]],
    skies: Sequence[Mapping[str, object]],
    active: int,
) -> dict[str, object]:
    """gpsd's POLL: wall-clock ``time_s`` and the cached reports of each active device."""
    return {
        "class": "POLL",
        "time": iso8601_ms(time_s),
        "active": active,
        "tpv": list(tpvs),
        "gst": list(gsts),
        "sky": list(skies),
    }


def markovgps_object(
    report: FilterReport,
    *,
    raw: Epoch | None = None,
    device: str | None = None,
    time_s: float | None = None,
) -> dict[str, object]:
    """The MARKOVGPS extension object (members in the module docstring)."""
    obj: dict[str, object] = {
        "class": "MARKOVGPS",
        "device": (device if device is not None else raw.device if raw else None) or None,
        "time": _time_member(time_s if time_s is not None else raw.time_s if raw else None),
    }
    if raw is not None:
        obj.update(mode=int(raw.mode), rawLat=raw.lat_deg, rawLon=raw.lon_deg, rawAlt=raw.alt_hae_m)
    for prefix, triple in (
        ("err", report.error_enu_m),
        ("sig", report.sigma_enu_m),
        ("innov", report.innovation_enu_m),
    ):
        if triple is not None:
            obj.update({prefix + "E": triple[0], prefix + "N": triple[1], prefix + "U": triple[2]})
    obj.update(
        nis=report.nis, gated=report.gated, nGated=report.gated_epochs, nEpochs=report.epochs
    )
    robust = {
        "nDownwt": report.downweighted_rows,
        "nReject": report.rejected_rows,
        "nErrRst": report.error_resets,
        "nReinit": report.reinits,
        "nTimeRej": report.time_rejects,
        "nUnconf": report.unconfirmed,
        "nStill": report.still_epochs,
        "nVelAside": report.velocity_set_aside,
    }
    obj.update({k: v for k, v in robust.items() if v is not None})
    return obj
