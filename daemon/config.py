"""The daemon's configuration: schema, built-in defaults, loading, validation, conversions.

The schema *is* the frozen dataclasses below: one per TOML table, one field per key, the
field's type saying what the key holds and its metadata how its value is checked (read by
:mod:`.toml_schema`). Every key is documented, with its unit and default, in
``config/markovgps.toml`` (which equals :data:`DEFAULTS`).

Resolution (:func:`resolve_config_path`, :func:`load_daemon_config`): ``--config FILE``,
else :data:`SYSTEM_CONFIG_PATH` when it exists, else the built-in defaults. A file may be
partial: it is merged over the defaults table by table, key by key (an array replaces the
default array whole). Naming ``motion.model`` takes that model's values
(:data:`MOTION_PRESETS`); an explicit ``alpha_per_s``/``sigma_x_mps`` that contradicts them
is an error (``model = "custom"`` takes them as given). Command-line flags go over the file
(:func:`apply_overrides`).

Validation reports every problem at once: :class:`ConfigInvalidError` (a
:class:`~markovgps.core.errors.ConfigError`) carries one :class:`ConfigProblem` per bad key,
each naming the file, the dotted key, what was expected and what was found; unknown keys
are problems too, with a "did you mean" when a valid key is close. Loading never changes
anything else, so a SIGHUP reload can call :func:`load_daemon_config` again and keep the
old configuration when it raises.
"""

from __future__ import annotations

import argparse
import enum
import ipaddress
import math
import os
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import tomli_w

from markovgps.core.design import AxisDesign, BankDesign, VelocityModel
from markovgps.core.errors import UriError
from markovgps.core.measurement import GstScaler
from markovgps.core.models import ErrorModel, VehicleModel
from markovgps.daemon.toml_schema import (
    CheckError,
    ConfigInvalidError,
    ConfigProblem,
    Problems,
    absolute_path,
    all_of,
    build,
    checks,
    convert,
    describe,
    literal,
    range_check,
    tables_of,
)
from markovgps.drivers.sources import uri as device_uris

if TYPE_CHECKING:
    from markovgps.core.tracker import TrackerDesign

__all__ = [  # the API the daemon and the CLI use; the problem types are re-exported
    "AXES",
    "BUILT_IN",
    "COMMAND_LINE",
    "DEFAULTS",
    "EX_CONFIG",
    "LISTENER_KEYS",
    "MOTION_PRESETS",
    "SYSTEM_CONFIG_PATH",
    "Config",
    "ConfigInvalidError",
    "ConfigProblem",
    "DeviceConfig",
    "ErrorAxisConfig",
    "ErrorConfig",
    "ErrorSource",
    "FilterConfig",
    "FrameConfig",
    "FrameReference",
    "ListenConfig",
    "LogConfig",
    "LogLevel",
    "MeasurementConfig",
    "MotionConfig",
    "MotionModel",
    "Overrides",
    "RecordingConfig",
    "StateConfig",
    "add_config_arguments",
    "add_config_file_argument",
    "add_override_arguments",
    "apply_overrides",
    "bank_design",
    "config_tables",
    "dump_config",
    "error_models",
    "gst_scaler",
    "is_loopback",
    "load_config",
    "load_daemon_config",
    "overrides_from_args",
    "parse_config",
    "parse_host_port",
    "resolve_config_path",
    "tracker_design",
    "vehicle_model",
    "white_sigmas",
    "with_error_axes",
    "with_error_models",
]

#: Read when no ``--config`` is given and the file exists (systemd's ConfigurationDirectory).
SYSTEM_CONFIG_PATH = Path("/etc/markovgps/markovgps.toml")
#: The ``file`` of problems found in command-line flags.
COMMAND_LINE = "command line"
#: The ``file`` of a configuration made of the built-in defaults alone.
BUILT_IN = "built-in defaults"
#: sysexits.h EX_CONFIG: the exit status for an invalid configuration (systemd does not restart).
EX_CONFIG = 78
#: Longest Unix socket path (sun_path holds 108 bytes with the terminating NUL).
_UNIX_PATH_MAX_BYTES = 107
AXES = ("east", "north", "up")
#: An IPv4 address or a host name (IPv6 addresses go in brackets).
_HOST_NAME = re.compile(r"[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?")


# -- value checks (field metadata) --

_POSITIVE = range_check(0.0, low_open=True)
_NON_NEGATIVE = range_check(0.0)
_AT_LEAST_ONE = range_check(1)
# Physical bounds: what the filter can square, exponentiate and invert in float64 without
# overflow or underflow (a sigma squared, beta^3 in sigma_w^2 = 4 beta^3 sigma_u^2, and the
# covariances built from them stay within about 1e-30..1e30).
_SIGMA_BOUND = range_check(high=1e6, why="m or m/s: larger ones overflow the filter")
_SIGMA = all_of(_NON_NEGATIVE, _SIGMA_BOUND)
_POSITIVE_SIGMA = all_of(_POSITIVE, _SIGMA_BOUND)
_RATE = range_check(
    1e-6, 100.0, why="1/s: correlation times from 10 ms to 11 days; others overflow the filter"
)
_DURATION = all_of(_POSITIVE, range_check(high=1e6, why="s: at most 11 days"))
#: The [listen] keys that name listeners.
LISTENER_KEYS = ("tcp", "unix", "nmea_tcp")
#: Clients at once: each is a file descriptor, and the listen backlog is a C int.
MAX_CLIENTS_LIMIT = 65535


def _ordered_positive_pair(value: tuple[float, float]) -> None:
    if not 0.0 < value[0] < value[1]:
        raise CheckError("[low, high] with 0 < low < high")


def _each_of_pair(check: Any) -> Any:
    """A check of both ends of a [low, high] pair with ``check``."""

    def pair(value: tuple[float, float]) -> None:
        for end in value:
            check(end)

    return pair


def _unix_socket_path(value: str) -> None:
    absolute_path(value)
    if len(os.fsencode(value)) > _UNIX_PATH_MAX_BYTES:
        raise CheckError(f"a Unix socket path of at most {_UNIX_PATH_MAX_BYTES} bytes")


def _device_uri(value: str) -> None:
    try:
        device_uris.parse(value)
    except UriError as err:
        schemes = ", ".join(s + ":" for s in device_uris.SCHEMES)
        reason = str(err).removeprefix(f"{value!r}: ")
        raise CheckError(f"a device URI ({schemes})", f"{literal(value)} ({reason})") from None


def _hex_bytes(value: str) -> None:
    try:
        data = bytes.fromhex(value)
    except ValueError:
        data = b""
    if not data:
        raise CheckError('bytes as hex digits, e.g. "b5 62 06 01" or "b5620601"')


def parse_host_port(text: str) -> tuple[str, int]:
    """``"HOST:PORT"`` or ``"[IPv6]:PORT"`` -> (host without brackets, port); ValueError."""
    if text.startswith("["):
        host, bracket, rest = text[1:].partition("]")
        if not bracket or not rest.startswith(":"):
            raise ValueError(text)
        ipaddress.IPv6Address(host)  # raises ValueError
        port_text = rest[1:]
    else:
        host, _, port_text = text.rpartition(":")
        if ":" in host or not _HOST_NAME.fullmatch(host):
            raise ValueError(text)  # an IPv6 address needs brackets
    if not host or not port_text.isdecimal() or not 0 <= int(port_text) <= 65535:
        raise ValueError(text)
    return host, int(port_text)


def _host_port(value: str) -> None:
    try:
        parse_host_port(value)
    except ValueError:
        raise CheckError(
            'HOST:PORT, e.g. "127.0.0.1:2948" or "[::1]:2948" (port 0..65535, 0 = any free)'
        ) from None


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback IP literals (127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: not resolved here, so it counts as remote


# -- the schema --


class MotionModel(enum.StrEnum):
    """The antenna's motion: a preset of :class:`MotionConfig`'s alpha and sigma_x, or
    ``custom``: the ``alpha_per_s`` and ``sigma_x_mps`` the file gives."""

    STATIC = "static"
    QUASI_STATIC = "quasi-static"
    VEHICLE = "vehicle"
    CUSTOM = "custom"


class FrameReference(enum.StrEnum):
    """Where the local east/north/up frame is anchored."""

    FIRST_FIX = "first-fix"
    FIXED = "fixed"


class ErrorSource(enum.StrEnum):
    """Where the error models come from (``adaptive``: learnt online, within bounds)."""

    CONFIGURED = "configured"
    CALIBRATED = "calibrated"
    ADAPTIVE = "adaptive"


class LogLevel(enum.StrEnum):
    """Logging threshold."""

    DEBUG = "debug"
    INFO = "info"
    WARNING = "warning"
    ERROR = "error"


@dataclass(frozen=True, slots=True, kw_only=True)
class DeviceConfig:
    """``[device]``: the receiver. ``setup`` holds hex strings of bytes sent after each open.
    ``gps_week`` is the GPS week (full, not modulo 1024) of measurements that carry only a
    time of week (RT17), used until the stream's ephemerides or a date hint give it."""

    uri: str = field(default="serial:/dev/gps-markovgps?baud=9600", metadata=checks(_device_uri))
    setup: tuple[str, ...] = field(default=(), metadata=checks(each=_hex_bytes))
    silence_timeout_s: float = field(default=5.0, metadata=checks(_POSITIVE))
    gps_week: int | None = field(default=None, metadata=checks(range_check(0, 9999)))

    @property
    def parsed_uri(self) -> device_uris.DeviceUri:
        """The validated device URI (:func:`markovgps.drivers.sources.uri.parse`)."""
        return device_uris.parse(self.uri)

    @property
    def setup_bytes(self) -> tuple[bytes, ...]:
        """The setup messages as bytes, in order."""
        return tuple(bytes.fromhex(text) for text in self.setup)


@dataclass(frozen=True, slots=True, kw_only=True)
class ListenConfig:
    """``[listen]``: the gpsd-JSON listeners (``tcp``, ``unix``) and plain NMEA (``nmea_tcp``)."""

    tcp: tuple[str, ...] = field(default=("127.0.0.1:2948",), metadata=checks(each=_host_port))
    unix: tuple[str, ...] = field(
        default=("/run/markovgps/markovgps.sock",), metadata=checks(each=_unix_socket_path)
    )
    nmea_tcp: tuple[str, ...] = field(default=(), metadata=checks(each=_host_port))
    allow_remote: bool = False
    #: Not a key: which of tcp/unix/nmea_tcp hold the built-in default (left out of the file,
    #: or set to the default's value) rather than listeners the file or ``--listen`` chose (a
    #: default listener that cannot be created is skipped, a chosen one is fatal).
    defaulted: frozenset[str] = field(
        default=frozenset(LISTENER_KEYS), compare=False, metadata={"not_a_key": True}
    )
    max_clients: int = field(
        default=128,
        metadata=checks(range_check(1, MAX_CLIENTS_LIMIT, why="one file descriptor each")),
    )
    client_queue_bytes: int = field(default=262144, metadata=checks(range_check(1024)))

    @property
    def tcp_endpoints(self) -> tuple[tuple[str, int], ...]:
        """``tcp`` as (host, port) pairs, brackets of IPv6 hosts removed."""
        return tuple(parse_host_port(text) for text in self.tcp)

    @property
    def nmea_tcp_endpoints(self) -> tuple[tuple[str, int], ...]:
        """``nmea_tcp`` as (host, port) pairs."""
        return tuple(parse_host_port(text) for text in self.nmea_tcp)


@dataclass(frozen=True, slots=True, kw_only=True)
class FrameConfig:
    """``[frame]``: the local ENU frame. ``lat_deg``/``lon_deg``/``alt_m`` (WGS-84, height
    above the ellipsoid) are needed for ``reference = "fixed"`` and unused otherwise."""

    reference: FrameReference = FrameReference.FIRST_FIX
    lat_deg: float | None = field(default=None, metadata=checks(range_check(-90.0, 90.0)))
    lon_deg: float | None = field(default=None, metadata=checks(range_check(-180.0, 180.0)))
    alt_m: float | None = field(default=None, metadata=checks(range_check(-11000.0, 100000.0)))
    reanchor_distance_m: float = field(default=10000.0, metadata=checks(_POSITIVE))


@dataclass(frozen=True, slots=True, kw_only=True)
class MotionConfig:
    """``[motion]``: the vehicle model of MODEL.md section 3 (the same on every axis).

    A named preset (:data:`MOTION_PRESETS`) fixes ``alpha_per_s`` and ``sigma_x_mps``: an
    explicit key that contradicts it is an error, so that editing the name always takes
    effect. Other values need ``model = "custom"``, which a table that gives them without
    naming a model gets.
    """

    model: MotionModel = MotionModel.QUASI_STATIC
    alpha_per_s: float = field(default=0.05, metadata=checks(_RATE))
    sigma_x_mps: float = field(default=0.03, metadata=checks(_SIGMA))


#: The largest acceleration or braking of a road vehicle, m/s^2 (issue 9: 4 m/s^2
#: accelerating, 8 m/s^2 braking): the tracker's manoeuvre (Singer) noise is
#: sigma_a = MAX_ACCEL / 2 and a Doppler velocity that changes by no more than MAX_ACCEL * dt
#: is taken at full weight (core/tracker.py).
MAX_ACCEL_MPS2 = 8.0
#: The largest climb rate of a road vehicle, m/s: a 10 % grade at 30 m/s.
MAX_CLIMB_MPS = 3.0


#: The alpha (1/s) and sigma_x (m/s) of each motion model.
MOTION_PRESETS: Mapping[MotionModel, MotionConfig] = {
    MotionModel.STATIC: MotionConfig(model=MotionModel.STATIC, alpha_per_s=1.0, sigma_x_mps=0.0),
    MotionModel.QUASI_STATIC: MotionConfig(),
    MotionModel.VEHICLE: MotionConfig(model=MotionModel.VEHICLE, alpha_per_s=0.02, sigma_x_mps=2.0),
}


@dataclass(frozen=True, slots=True, kw_only=True)
class MeasurementConfig:
    """``[measurement]``: the velocity model and the white noise V, per axis east/north/up."""

    velocity: VelocityModel = VelocityModel.DOPPLER
    sigma_p_m: tuple[float, float, float] = field(
        default=(0.3, 0.3, 0.6), metadata=checks(each=_POSITIVE_SIGMA)
    )
    sigma_v_mps: tuple[float, float, float] = field(
        default=(0.1, 0.1, 0.2), metadata=checks(each=_POSITIVE_SIGMA)
    )
    use_gst: bool = True
    gst_reference_time_s: float = field(default=600.0, metadata=checks(_POSITIVE))


@dataclass(frozen=True, slots=True, kw_only=True)
class ErrorAxisConfig:
    """``[filter.error.<axis>]``: the receiver's position error on one axis, as components.

    * slow, always present: the second-order Gauss-Markov process of MODEL.md section 2,
      rate ``beta_per_s`` (1/s) and standard deviation ``sigma_u_m`` (m); autocovariance
      ``sigma_u^2 exp(-beta t) (1 + beta t)``;
    * fast: a Gauss-Markov process of 1/e correlation time ``fast_tau_s`` (s) and
      standard deviation ``fast_sigma_m`` (m), of order ``fast_order``: 1 (GM1, autocovariance
      ``fast_sigma^2 exp(-t / fast_tau)``) or 2 (GM2 of rate ``2.146 / fast_tau``,
      ``fast_sigma^2 exp(-b t) (1 + b t)``). ``fast_sigma_m = 0`` (or either key None) leaves
      it out; ``fast_tau_s`` shorter than the slow part's correlation time ``2.146 / beta``
      (a file that sets a slow part as fast as the default fast one, and no fast key, drops
      the default fast part);
    * steps, optional: occasional jumps of the error (a satellite-set change), of 1-sigma
      size ``step_sigma_m`` (m) every ``step_interval_s`` (s) on average. As a random walk
      the steps diffuse at ``step_sigma^2 / step_interval`` (m^2/s); ``step_sigma_m`` alone
      is the size a normal step has (for the white-noise floor or a robust update).
      ``step_interval_s`` needs ``step_sigma_m``.

    The white noise on top of these is ``[measurement] sigma_p_m``.

    The defaults are a guess at a modern 1-3 m receiver that spans the time scales real
    receivers show (issue 9: the MTK3339's slow error has beta 3e-4 to 8e-4 1/s, and on
    top a part that changes within minutes; other receivers decorrelate within minutes):
    slow 1.2 m (2.4 m vertically, :class:`ErrorConfig`) with a correlation time of
    2.146 / 0.001 = 36 minutes, fast 1.0 m (2.0 m vertically) over 150 s. A single GM2 of
    a few minutes claims to average out an error it cannot (served sigmas too small); a
    single slow GM2 carries a fast change as the slow error's rate u' and extrapolates it
    for tens of minutes, and weighs the first fixes of a static antenna for an hour.
    """

    beta_per_s: float = field(default=0.001, metadata=checks(_RATE))
    sigma_u_m: float = field(default=1.2, metadata=checks(_SIGMA))
    fast_tau_s: float | None = field(default=150.0, metadata=checks(_DURATION))
    fast_sigma_m: float | None = field(default=1.0, metadata=checks(_SIGMA))
    fast_order: int = field(default=1, metadata=checks(range_check(1, 2)))
    step_sigma_m: float | None = field(default=None, metadata=checks(_SIGMA))
    step_interval_s: float | None = field(default=None, metadata=checks(_DURATION))

    @property
    def has_fast(self) -> bool:
        """True when the fast first-order component is configured (both of its keys)."""
        return self.fast_tau_s is not None and self.fast_sigma_m is not None

    @property
    def step_diffusion_m2_per_s(self) -> float | None:
        """``step_sigma_m^2 / step_interval_s``, m^2/s: the steps as a random walk (or None)."""
        if self.step_sigma_m is None or self.step_interval_s is None:
            return None
        return self.step_sigma_m**2 / self.step_interval_s


@dataclass(frozen=True, slots=True, kw_only=True)
class ErrorConfig:
    """``[filter.error]``: the per-axis error models and where they come from."""

    source: ErrorSource = ErrorSource.CONFIGURED
    adaptive_beta_range_per_s: tuple[float, float] = field(
        default=(1e-4, 0.1),
        metadata=checks(all_of(_ordered_positive_pair, _each_of_pair(_RATE)), _POSITIVE),
    )
    adaptive_sigma_u_range_m: tuple[float, float] = field(
        default=(0.1, 50.0),
        metadata=checks(all_of(_ordered_positive_pair, _each_of_pair(_SIGMA_BOUND)), _POSITIVE),
    )
    east: ErrorAxisConfig = field(default_factory=ErrorAxisConfig)
    north: ErrorAxisConfig = field(default_factory=ErrorAxisConfig)
    up: ErrorAxisConfig = field(
        default_factory=lambda: ErrorAxisConfig(sigma_u_m=2.4, fast_sigma_m=2.0)
    )

    @property
    def axes(self) -> tuple[ErrorAxisConfig, ErrorAxisConfig, ErrorAxisConfig]:
        """(east, north, up)."""
        return self.east, self.north, self.up


@dataclass(frozen=True, slots=True, kw_only=True)
class FilterConfig:
    """``[filter]``: the Kalman filter's gate, resets and error models."""

    gate: bool = True
    gate_probability: float = field(
        default=0.9999, metadata=checks(range_check(0.0, 1.0, low_open=True, high_open=True))
    )
    outage_limit_s: float = field(default=30.0, metadata=checks(_POSITIVE))
    reject_streak_reset: int = field(default=10, metadata=checks(_AT_LEAST_ONE))
    rtk_passthrough: bool = True
    reset_on_quality_change: bool = True
    error: ErrorConfig = field(default_factory=ErrorConfig)

    @property
    def gate_probability_or_none(self) -> float | None:
        """The gate probability for :class:`~markovgps.core.kalman.KalmanBank` (None: off)."""
        return self.gate_probability if self.gate else None


@dataclass(frozen=True, slots=True, kw_only=True)
class StateConfig:
    """``[state]``: the filter state saved across restarts."""

    directory: str = field(default="/var/lib/markovgps", metadata=checks(absolute_path))
    save_interval_s: float = field(default=300.0, metadata=checks(_POSITIVE))
    max_age_s: float = field(default=3600.0, metadata=checks(_POSITIVE))
    max_distance_m: float = field(default=50.0, metadata=checks(_POSITIVE))


@dataclass(frozen=True, slots=True, kw_only=True)
class RecordingConfig:
    """``[recording]``: the daemon's own recording of the receiver's raw bytes."""

    enabled: bool = False
    directory: str = field(default="/var/lib/markovgps/recordings", metadata=checks(absolute_path))
    rotate_bytes: int = field(default=64 * 1024 * 1024, metadata=checks(range_check(4096)))
    rotate_s: float = field(default=86400.0, metadata=checks(_POSITIVE))


@dataclass(frozen=True, slots=True, kw_only=True)
class LogConfig:
    """``[log]``."""

    level: LogLevel = LogLevel.INFO


@dataclass(frozen=True, slots=True, kw_only=True)
class Config:
    """The whole configuration; ``loaded_from`` is not a key: the file it came from."""

    device: DeviceConfig = field(default_factory=DeviceConfig)
    listen: ListenConfig = field(default_factory=ListenConfig)
    frame: FrameConfig = field(default_factory=FrameConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    measurement: MeasurementConfig = field(default_factory=MeasurementConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    state: StateConfig = field(default_factory=StateConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    log: LogConfig = field(default_factory=LogConfig)
    loaded_from: str = field(default=BUILT_IN, compare=False, metadata={"not_a_key": True})


DEFAULTS = Config()


# -- presets --


_MOTION_VALUES = ("alpha_per_s", "sigma_x_mps")


def _motion_preset(cls: Any, given: Mapping[str, object], fallback: Any) -> Any:
    """A ``[motion]`` table naming a preset falls back to that model's alpha and sigma; one
    that gives alpha or sigma without naming a model is ``custom``."""
    if cls is not MotionConfig:
        return fallback
    model = given.get("model")
    if isinstance(model, str) and model in tuple(MotionModel):
        return MOTION_PRESETS.get(MotionModel(model), replace(fallback, model=MotionModel(model)))
    if model is None and any(name in given for name in _MOTION_VALUES):
        return replace(fallback, model=MotionModel.CUSTOM)
    return fallback


def _check_motion(given: object, motion: MotionConfig, out: Problems) -> None:
    """A named preset's explicit alpha/sigma must be the preset's; ``custom`` needs both."""
    if not isinstance(given, Mapping) or "model" not in given:
        return
    preset = MOTION_PRESETS.get(motion.model)
    for name in _MOTION_VALUES:
        value = getattr(motion, name)
        if preset is None:
            if name not in given:
                out.add(f"motion.{name}", 'a value (required with model = "custom")', "no value")
            continue
        wanted = getattr(preset, name)
        if name in given and not math.isclose(value, wanted, rel_tol=1e-9, abs_tol=1e-12):
            out.add(
                f"motion.{name}",
                f'{wanted:g} (the value of model = "{motion.model}"), or no {name} key; '
                f'set model = "custom" to use another value',
                describe(given[name]),
            )


# -- checks across keys --


def _check_listeners(
    listen: ListenConfig, out: Problems, keys: Mapping[str, str] | None = None
) -> None:
    """Non-loopback hosts need ``allow_remote``; ``keys`` renames the keys (command line)."""
    if listen.allow_remote:
        return
    for name in ("tcp", "nmea_tcp"):
        for i, text in enumerate(getattr(listen, name)):
            try:
                host, _ = parse_host_port(text)
            except ValueError:
                continue  # reported already
            if not is_loopback(host):
                key = keys[name] if keys and name in keys else f"listen.{name}[{i}]"
                out.add(
                    key,
                    "a loopback host (127.0.0.1, [::1], localhost) unless the configuration "
                    "sets listen.allow_remote = true",
                    describe(text),
                )


def _subtable(tables: Mapping[str, Any], *keys: str) -> Mapping[str, Any]:
    """The table at ``keys`` in parsed TOML, or {} where a level is missing or not a table
    (which the schema reports on its own)."""
    t: object = tables
    for key in keys:
        t = t.get(key) if isinstance(t, Mapping) else None
    return t if isinstance(t, Mapping) else {}


def _fast_separable(comp: ErrorAxisConfig) -> bool:
    """True unless a fast part is set whose correlation time is not shorter than the slow
    part's 2.146 / beta (then the two cannot be told apart)."""
    if comp.fast_tau_s is None or not comp.fast_sigma_m:
        return True
    return comp.fast_tau_s < ErrorModel(comp.beta_per_s, comp.sigma_u_m).tau_star_s


def _without_unfit_default_fast(cfg: Config, tables: Mapping[str, Any]) -> Config:
    """``cfg`` with the built-in fast component left out of each axis whose file table sets
    no fast key and whose slow part is at least as fast as it (a user who describes an
    error of seconds means that error, not one with a 150 s part on top)."""
    err = cfg.filter.error
    axes = [
        comp
        if _fast_separable(comp)
        or {"fast_tau_s", "fast_sigma_m"} & set(_subtable(tables, "filter", "error", name))
        else replace(comp, fast_sigma_m=0.0)
        for name, comp in zip(AXES, err.axes, strict=True)
    ]
    if tuple(axes) == err.axes:
        return cfg
    return with_error_axes(cfg, axes, err.source)


def _check_error_components(error: ErrorConfig, out: Problems) -> None:
    """The optional error components of each axis: whole, and separable from the slow part."""
    for axis, comp in zip(AXES, error.axes, strict=True):
        key = f"filter.error.{axis}"
        if any(p.key.startswith(key + ".") for p in out.items):
            continue  # a key of this axis is invalid already (and kept its fallback)
        if not _fast_separable(comp):
            slow_s = ErrorModel(comp.beta_per_s, comp.sigma_u_m).tau_star_s  # 2.146 / beta
            out.add(
                f"{key}.fast_tau_s",
                f"a correlation time shorter than the slow part's 2.146/beta_per_s = "
                f"{slow_s:g} s (else fast and slow components cannot be told apart; "
                f"{key}.fast_sigma_m = 0 leaves the fast part out)",
                describe(comp.fast_tau_s),
            )
        if comp.step_interval_s is not None and comp.step_sigma_m is None:
            out.add(
                f"{key}.step_sigma_m",
                f"a value (the steps' size is needed with {key}.step_interval_s)",
                "no value",
            )


def _check_across(cfg: Config, out: Problems) -> None:
    _check_listeners(cfg.listen, out)
    _check_error_components(cfg.filter.error, out)
    frame = cfg.frame
    if frame.reference is FrameReference.FIXED:
        for name in ("lat_deg", "lon_deg", "alt_m"):
            if getattr(frame, name) is None and not out.has(f"frame.{name}"):
                out.add(
                    f"frame.{name}",
                    'a number (required with frame.reference = "fixed")',
                    "no value",
                )
    if cfg.measurement.velocity is VelocityModel.PAPER:
        alpha = cfg.motion.alpha_per_s
        for axis, error in zip(AXES, cfg.filter.error.axes, strict=True):
            if abs(alpha - error.beta_per_s) <= 0.01 * max(alpha, error.beta_per_s):
                out.add(
                    "motion.alpha_per_s",
                    f"a rate at least 1% away from filter.error.{axis}.beta_per_s = "
                    f'{error.beta_per_s:g} (with measurement.velocity = "paper", alpha = beta '
                    "makes motion and error inseparable, MODEL.md section 5)",
                    describe(alpha),
                )


# -- loading --


def resolve_config_path(
    explicit: Path | None, system_path: Path = SYSTEM_CONFIG_PATH
) -> Path | None:
    """``explicit`` if given, else ``system_path`` when it exists, else None (the defaults)."""
    if explicit is not None:
        return explicit
    return system_path if system_path.exists() else None


def parse_config(tables: Mapping[str, Any], file: str = BUILT_IN) -> Config:
    """The validated configuration of parsed TOML ``tables`` over :data:`DEFAULTS`.

    Raises :class:`ConfigInvalidError` listing every problem (``file`` names the source).
    """
    out = Problems(file)
    cfg: Config = _without_unfit_default_fast(
        build(Config, tables, DEFAULTS, out, preset=_motion_preset), tables
    )
    if not any(p.key.startswith("motion.") for p in out.items):
        _check_motion(tables.get("motion"), cfg.motion, out)
    _check_across(cfg, out)
    out.raise_if_any()
    # a listener key left out, or set to its built-in default (as the example file does), is
    # the default's: skipped with a warning when it cannot be created, not fatal
    listen = replace(
        cfg.listen,
        defaulted=frozenset(
            k for k in LISTENER_KEYS if getattr(cfg.listen, k) == getattr(DEFAULTS.listen, k)
        ),
    )
    return replace(cfg, listen=listen, loaded_from=file)


def load_config(path: Path | None) -> Config:
    """The configuration in the TOML file ``path`` (None: the built-in defaults).

    Raises :class:`ConfigInvalidError` for an unreadable file, bad TOML or invalid keys; it
    changes nothing, so a reload can keep the old configuration when this raises.
    """
    if path is None:
        return DEFAULTS
    out = Problems(str(path))
    try:
        # utf-8-sig: a byte-order mark (Windows editors write one) is accepted and skipped
        tables = tomllib.loads(path.read_bytes().decode("utf-8-sig"))
    except OSError as err:
        out.add("", "a readable TOML file", err.strerror or str(err))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        out.add("", "valid TOML (UTF-8)", str(err))
    except RecursionError:
        out.add("", "valid TOML", "arrays or tables nested too deeply to read")
    out.raise_if_any()
    try:
        return parse_config(tables, str(path))
    except RecursionError:  # a deep array that TOML could read but a check could not walk
        out.add("", "a configuration", "arrays or tables nested too deeply to check")
        out.raise_if_any()
        raise


# -- command-line overrides --


@dataclass(frozen=True, slots=True, kw_only=True)
class Overrides:
    """Command-line values that go over the file.

    ``listen`` (``--listen``, repeatable) replaces the configured gpsd-JSON listeners
    (``listen.tcp`` and ``listen.unix``; plain NMEA stays): ``tcp://HOST:PORT``,
    ``tcp://[IPv6]:PORT`` or ``unix:PATH`` (a relative PATH is made absolute).
    """

    device_uri: str | None = None
    listen: tuple[str, ...] = ()
    log_level: str | None = None


def apply_overrides(cfg: Config, overrides: Overrides) -> Config:
    """``cfg`` with the command-line values; ConfigInvalidError (file "command line")."""
    out = Problems(COMMAND_LINE)
    device, listen, log = cfg.device, cfg.listen, cfg.log
    if overrides.device_uri is not None:
        try:
            _device_uri(overrides.device_uri)
            device = replace(device, uri=device_uris.parse(overrides.device_uri).text)
        except CheckError as bad:
            out.add("--device", bad.expected, bad.found or describe(overrides.device_uri))
    if overrides.listen:
        tcp: list[str] = []
        unix: list[str] = []
        for text in overrides.listen:
            try:
                _listen_address(text, tcp, unix)
            except CheckError as bad:
                out.add("--listen", bad.expected, describe(text))
        listen = replace(
            listen, tcp=tuple(tcp), unix=tuple(unix), defaulted=listen.defaulted - {"tcp", "unix"}
        )
        _check_listeners(listen, out, {"tcp": "--listen"})
    if overrides.log_level is not None:
        level = convert(LogLevel, overrides.log_level, "--log-level", out)
        if isinstance(level, LogLevel):
            log = replace(log, level=level)
    out.raise_if_any()
    return replace(cfg, device=device, listen=listen, log=log)


def _listen_address(text: str, tcp: list[str], unix: list[str]) -> None:
    scheme, colon, rest = text.partition(":")
    if scheme == "tcp" and rest.startswith("//"):
        _host_port(rest[2:])
        tcp.append(rest[2:])
        return
    if scheme == "unix" and colon and rest:
        path = os.path.abspath(rest)
        _unix_socket_path(path)
        unix.append(path)
        return
    try:  # HOST:PORT, as the configuration's listen.tcp and watch take it
        parse_host_port(text)
    except ValueError:
        raise CheckError("tcp://HOST:PORT, HOST:PORT, tcp://[IPv6]:PORT or unix:PATH") from None
    tcp.append(text)


def add_override_arguments(parser: argparse.ArgumentParser) -> None:
    """``--device URI`` and ``--listen ADDRESS`` (repeatable): see :class:`Overrides`."""
    parser.add_argument(
        "--device",
        metavar="URI",
        default=None,
        help="device URI, or a bare /dev/ path for serial: (overrides device.uri)",
    )
    parser.add_argument(
        "--listen",
        metavar="ADDRESS",
        action="append",
        default=[],
        help="HOST:PORT, tcp://HOST:PORT, tcp://[::1]:PORT or unix:PATH; repeatable; replaces the "
        "configured gpsd-JSON listeners (listen.tcp, listen.unix)",
    )


def add_config_file_argument(parser: argparse.ArgumentParser) -> None:
    """``--config FILE`` (default: :data:`SYSTEM_CONFIG_PATH` when it exists, else the defaults)."""
    parser.add_argument(
        "--config",
        metavar="FILE",
        type=Path,
        default=None,
        help=f"configuration file (default: {SYSTEM_CONFIG_PATH} when it exists, "
        "else the built-in defaults)",
    )


def add_config_arguments(parser: argparse.ArgumentParser) -> None:
    """``--config FILE`` and the overrides of :func:`add_override_arguments`."""
    add_config_file_argument(parser)
    add_override_arguments(parser)


def overrides_from_args(args: argparse.Namespace, log_level: str | None = None) -> Overrides:
    """The :class:`Overrides` of parsed ``--device``/``--listen`` (and a log level, if any)."""
    return Overrides(device_uri=args.device, listen=tuple(args.listen or ()), log_level=log_level)


def load_daemon_config(
    explicit: Path | None,
    overrides: Overrides = Overrides(),
    system_path: Path = SYSTEM_CONFIG_PATH,
) -> Config:
    """Resolve, load, validate and override: the daemon's configuration (start and SIGHUP).

    Raises :class:`ConfigInvalidError`; the caller keeps its old configuration then (or exits
    with :data:`EX_CONFIG` at start).
    """
    return apply_overrides(load_config(resolve_config_path(explicit, system_path)), overrides)


# -- writing --


def config_tables(cfg: Config) -> dict[str, Any]:
    """``cfg`` as TOML tables: every key that has a value (unset optional keys are left out),
    except a preset motion model's alpha and sigma, which the model's name alone gives."""
    tables = tables_of(cfg)
    if cfg.motion.model in MOTION_PRESETS:
        for name in _MOTION_VALUES:
            del tables["motion"][name]
    return tables


def with_error_models(
    cfg: Config,
    models: Sequence[ErrorModel],
    source: ErrorSource = ErrorSource.CALIBRATED,
) -> Config:
    """``cfg`` with the error models (east, north, up) replaced, e.g. by a calibration."""
    axes = [single_gm2_axis(m.beta_per_s, m.sigma_u_m) for m in models]
    return with_error_axes(cfg, axes, source)


def single_gm2_axis(beta_per_s: float, sigma_u_m: float) -> ErrorAxisConfig:
    """An axis whose error is one GM2 and nothing else (the paper's model): the built-in
    fast component explicitly left out (``fast_sigma_m = 0``), so that a file written from
    it means the same when read back over the defaults."""
    return ErrorAxisConfig(beta_per_s=beta_per_s, sigma_u_m=sigma_u_m, fast_sigma_m=0.0)


def with_error_axes(
    cfg: Config,
    axes: Sequence[ErrorAxisConfig],
    source: ErrorSource = ErrorSource.CALIBRATED,
) -> Config:
    """``cfg`` with the error components of (east, north, up) replaced."""
    east, north, up = axes
    error = replace(cfg.filter.error, source=source, east=east, north=north, up=up)
    return replace(cfg, filter=replace(cfg.filter, error=error))


def dump_config(cfg: Config) -> str:
    """A complete TOML file of ``cfg`` (every key) that :func:`load_config` reads back equal."""
    return tomli_w.dumps(config_tables(cfg))


# -- conversions to the core --


def vehicle_model(cfg: Config) -> VehicleModel:
    """The motion model of every axis."""
    return VehicleModel(cfg.motion.alpha_per_s, cfg.motion.sigma_x_mps)


def error_models(cfg: Config) -> tuple[ErrorModel, ErrorModel, ErrorModel]:
    """The configured error models (east, north, up)."""
    e, n, u = (ErrorModel(a.beta_per_s, a.sigma_u_m) for a in cfg.filter.error.axes)
    return e, n, u


def bank_design(cfg: Config) -> BankDesign:
    """The augmented filter bank: axes east, north, up with the motion and error models."""
    vehicle = vehicle_model(cfg)
    axes = tuple(AxisDesign(vehicle, error) for error in error_models(cfg))
    return BankDesign(axes, cfg.measurement.velocity)


def tracker_design(cfg: Config) -> TrackerDesign:
    """The daemon's robust filter (core/tracker.py) for ``cfg``: motion ``static`` (or
    sigma_x = 0) holds the position; ``vehicle`` and ``quasi-static`` (the default) are the
    Singer manoeuvre model driven by the Doppler velocity, which finds out by itself
    whether the antenna stands still (its Doppler velocity says so) or drives; ``custom``
    is the GM velocity of alpha, sigma_x. The error per axis: the slow GM2, the fast GM1
    when configured, the step size (default 1 m, a satellite change of a 1-3 m receiver)."""
    from markovgps.core.tracker import ErrorComponents, Motion, MotionKind, TrackerDesign

    m = cfg.motion
    if m.model is MotionModel.STATIC or m.sigma_x_mps == 0.0:
        motion = Motion(MotionKind.STATIC, max_accel_mps2=MAX_ACCEL_MPS2)
    elif m.model in (MotionModel.VEHICLE, MotionModel.QUASI_STATIC):
        motion = Motion(MotionKind.KINEMATIC, max_accel_mps2=MAX_ACCEL_MPS2)
    else:
        motion = Motion(MotionKind.GM_VELOCITY, vehicle_model(cfg), MAX_ACCEL_MPS2)
    # vertically a road vehicle accelerates far less (grade changes, bumps): an eighth
    vertical = replace(motion, max_accel_mps2=MAX_ACCEL_MPS2 / 8.0, max_speed_mps=MAX_CLIMB_MPS)
    errors = []
    for axis in cfg.filter.error.axes:
        errors.append(
            ErrorComponents(
                slow=ErrorModel(axis.beta_per_s, axis.sigma_u_m),
                fast_tau_s=axis.fast_tau_s if axis.fast_tau_s is not None else 60.0,
                fast_sigma_m=(axis.fast_sigma_m or 0.0) if axis.has_fast else 0.0,
                step_sigma_m=axis.step_sigma_m if axis.step_sigma_m is not None else 1.0,
            )
        )
    return TrackerDesign((motion, motion, vertical), (errors[0], errors[1], errors[2]))


def white_sigmas(cfg: Config) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(sigma_p_m, sigma_v_mps): the white-noise sigmas per axis east, north, up (m, m/s)."""
    return cfg.measurement.sigma_p_m, cfg.measurement.sigma_v_mps


def gst_scaler(cfg: Config) -> GstScaler:
    """The R policy of :mod:`markovgps.core.measurement` with the configured white sigmas.

    With ``measurement.use_gst = false`` the caller passes no GST figures
    (``variances(None, dt_s)``), which gives the configured R unscaled.
    """
    sigma_p_m, sigma_v_mps = white_sigmas(cfg)
    return GstScaler(sigma_p_m, sigma_v_mps, cfg.measurement.gst_reference_time_s)
