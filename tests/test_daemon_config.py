"""The daemon's configuration: defaults = the example file, merging, every error at once,
overrides, round trip through TOML, conversions to the core, and `markovgps check-config`."""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any, get_type_hints

import pytest

from markovgps.core.design import VelocityModel
from markovgps.core.errors import ConfigError
from markovgps.core.models import ErrorModel
from markovgps.daemon import config as cfgmod
from markovgps.daemon.config import (
    DEFAULTS,
    ConfigInvalidError,
    ConfigProblem,
    ErrorAxisConfig,
    Overrides,
    apply_overrides,
    dump_config,
    load_config,
    load_daemon_config,
    tracker_design,
)
from markovgps.daemon.toml_schema import key_fields
from markovgps.daemon.tracking.build import filter_from_config
from markovgps.drivers.sources.uri import SerialSettings, TcpSettings

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "config" / "markovgps.toml"


def write(tmp_path: Path, text: str, name: str = "markovgps.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def problems_of(path: Path) -> list[ConfigProblem]:
    with pytest.raises(ConfigInvalidError) as caught:
        load_config(path)
    assert isinstance(caught.value, ConfigError)
    return list(caught.value.problems)


def problem(problems: list[ConfigProblem], key: str) -> ConfigProblem:
    found = [p for p in problems if p.key == key]
    assert len(found) == 1, (key, problems)
    return found[0]


def schema_keys(cls: Any = cfgmod.Config, prefix: str = "") -> set[str]:
    """Every dotted key of the schema, optional ones included."""
    keys: set[str] = set()
    hints = get_type_hints(cls)
    for f in key_fields(cls):  # not loaded_from, listen.defaulted: not keys
        dotted = prefix + f.name
        if dataclasses.is_dataclass(hints[f.name]):
            keys |= schema_keys(hints[f.name], dotted + ".")
        else:
            keys.add(dotted)
    return keys


def flat_keys(tables: dict[str, Any], prefix: str = "") -> set[str]:
    keys: set[str] = set()
    for name, value in tables.items():
        if isinstance(value, dict):
            keys |= flat_keys(value, prefix + name + ".")
        else:
            keys.add(prefix + name)
    return keys


# -- the example file -----------------------------------------------------------------------


def test_example_file_equals_the_built_in_defaults() -> None:
    assert load_config(EXAMPLE) == DEFAULTS
    # it sets every key that has a default (not just a part merged over the defaults)
    with EXAMPLE.open("rb") as stream:
        tables = tomllib.load(stream)
    assert flat_keys(tables) == flat_keys(cfgmod.config_tables(DEFAULTS))


def test_error_components_are_read_with_their_units(tmp_path: Path) -> None:
    cfg = load_config(
        write(
            tmp_path,
            "[filter.error.east]\nbeta_per_s = 5e-4\nsigma_u_m = 1.2\nfast_tau_s = 60\n"
            "fast_sigma_m = 0.7\nstep_sigma_m = 0.8\nstep_interval_s = 1200\nfast_order = 2\n",
        )
    )
    east = cfg.filter.error.east
    assert (east.fast_tau_s, east.fast_sigma_m, east.step_sigma_m) == (60.0, 0.7, 0.8)
    north = cfg.filter.error.north
    assert (east.fast_order, north.fast_order) == (2, 1)
    assert east.step_diffusion_m2_per_s == pytest.approx(0.8**2 / 1200, rel=1e-15)
    assert north.step_diffusion_m2_per_s is None
    # the axes the file leaves alone keep the built-in two-scale model
    assert north == DEFAULTS.filter.error.north and north.has_fast


def test_the_built_in_fast_part_yields_to_a_slow_part_as_fast(tmp_path: Path) -> None:
    """A file that sets a slow part of seconds and no fast key means that error alone: the
    built-in 150 s fast part is left out there (it could not be told apart), kept elsewhere;
    a fast part the file gives itself is checked, not dropped."""
    cfg = load_config(write(tmp_path, "[filter.error.east]\nbeta_per_s = 0.05\n"))
    east, north = cfg.filter.error.east, cfg.filter.error.north
    assert east.beta_per_s == 0.05 and east.fast_sigma_m == 0.0
    assert north == DEFAULTS.filter.error.north
    # and the tracker then carries no fast state on that axis
    design = tracker_design(cfg)
    assert not design.error[0].has_fast and design.error[1].has_fast
    (found,) = problems_of(
        write(tmp_path, "[filter.error.east]\nbeta_per_s = 0.05\nfast_sigma_m = 1.0\n")
    )
    assert found.key == "filter.error.east.fast_tau_s"


def test_example_file_documents_every_key() -> None:
    """Each key of the schema appears, set or commented out, under its table, after a comment."""
    table = ""
    seen: set[str] = set()
    previous = ""
    for line in EXAMPLE.read_text(encoding="utf-8").splitlines():
        header = re.fullmatch(r"\[([a-z_.]+)\]", line)
        key = re.fullmatch(r"(?:# )?([a-z_]+) = .+", line)
        if header:
            table = header[1]
        elif key:
            assert previous.startswith("#"), f"{table}.{key[1]} has no comment before it"
            seen.add(f"{table}.{key[1]}")
        previous = line
    assert seen == schema_keys()


# -- merging ----------------------------------------------------------------------------------


def test_partial_file_merges_key_by_key_over_the_defaults(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "[listen]\nmax_clients = 7\n"
        "[filter]\ngate = false\n"
        "[filter.error.up]\nsigma_u_m = 2\n"
        '[measurement]\nsigma_p_m = [1, 2, 3.5]\nvelocity = "paper"\n',
    )
    cfg = load_config(path)
    error = dataclasses.replace(
        DEFAULTS.filter.error,
        up=dataclasses.replace(DEFAULTS.filter.error.up, sigma_u_m=2.0),
    )
    expected = dataclasses.replace(
        DEFAULTS,
        listen=dataclasses.replace(DEFAULTS.listen, max_clients=7),
        filter=dataclasses.replace(DEFAULTS.filter, gate=False, error=error),
        measurement=dataclasses.replace(
            DEFAULTS.measurement, sigma_p_m=(1.0, 2.0, 3.5), velocity=VelocityModel.PAPER
        ),
    )
    assert cfg == expected
    assert cfg.loaded_from == str(path)
    assert cfg.filter.gate_probability_or_none is None
    assert isinstance(cfg.measurement.sigma_p_m[0], float)


def test_naming_a_motion_model_brings_its_alpha_and_sigma(tmp_path: Path) -> None:
    vehicle = load_config(write(tmp_path, '[motion]\nmodel = "vehicle"\n')).motion
    assert (vehicle.alpha_per_s, vehicle.sigma_x_mps) == (0.02, 2.0)
    # an explicit key equal to the preset is fine
    static = load_config(write(tmp_path, '[motion]\nmodel = "static"\nalpha_per_s = 1\n'))
    assert (static.motion.alpha_per_s, static.motion.sigma_x_mps) == (1.0, 0.0)
    assert DEFAULTS.motion.alpha_per_s == 0.05
    assert DEFAULTS.motion.sigma_x_mps == 0.03


def test_explicit_motion_values_that_contradict_the_named_model_are_an_error(
    tmp_path: Path,
) -> None:
    """The trap of issue 9: editing the name of a file with explicit values changed nothing."""
    path = write(tmp_path, '[motion]\nmodel = "static"\nalpha_per_s = 0.05\nsigma_x_mps = 0.03\n')
    found = problems_of(path)
    assert [p.key for p in found] == ["motion.alpha_per_s", "motion.sigma_x_mps"]
    assert 'the value of model = "static"' in found[0].expected
    assert 'model = "custom"' in found[0].expected
    assert found[0].file == str(path) and "0.05" in found[0].found


def test_custom_motion_takes_the_given_values(tmp_path: Path) -> None:
    named = load_config(
        write(tmp_path, '[motion]\nmodel = "custom"\nalpha_per_s = 0.1\nsigma_x_mps = 0.5\n')
    ).motion
    assert (named.model, named.alpha_per_s, named.sigma_x_mps) == ("custom", 0.1, 0.5)
    unnamed = load_config(write(tmp_path, "[motion]\nalpha_per_s = 0.2\n")).motion
    assert (unnamed.model, unnamed.alpha_per_s) == ("custom", 0.2)
    (missing,) = problems_of(write(tmp_path, '[motion]\nmodel = "custom"\nalpha_per_s = 1\n'))
    assert missing.key == "motion.sigma_x_mps" and "custom" in missing.expected
    # written back: a preset by its name alone, custom values explicitly
    text = dump_config(dataclasses.replace(DEFAULTS, motion=named))
    assert load_config(write(tmp_path, text)).motion == named
    vehicle = load_config(write(tmp_path, '[motion]\nmodel = "vehicle"\n'))
    assert tomllib.loads(dump_config(vehicle))["motion"] == {"model": "vehicle"}


def test_resolution_order(tmp_path: Path) -> None:
    system = tmp_path / "etc.toml"
    explicit = write(tmp_path, "[listen]\nmax_clients = 3\n", "explicit.toml")
    assert cfgmod.resolve_config_path(None, system) is None
    assert load_daemon_config(None, system_path=system) == DEFAULTS
    write(tmp_path, "[listen]\nmax_clients = 5\n", "etc.toml")
    assert cfgmod.resolve_config_path(None, system) == system
    assert load_daemon_config(None, system_path=system).listen.max_clients == 5
    assert load_daemon_config(explicit, system_path=system).listen.max_clients == 3


# -- errors -----------------------------------------------------------------------------------

MANY_ERRORS = """\
[device]
uri = "serial:"
silence_timeout_s = "5"
setup = ["b5 62", "not hex"]

[listen]
tcp = ["127.0.0.1"]
nmea_tcp = ["192.0.2.1:10110"]

[filter]
gate_probability = 1

[filter.error.east]
beta_pers = 0.1
"""


def test_every_error_is_reported_at_once_with_file_key_expected_found(tmp_path: Path) -> None:
    path = write(tmp_path, MANY_ERRORS)
    problems = problems_of(path)
    assert len(problems) == 7, problems
    assert all(p.file == str(path) for p in problems)

    wrong_type = problem(problems, "device.silence_timeout_s")
    assert wrong_type.expected == "a number"
    assert wrong_type.found == '"5" (string)'

    out_of_range = problem(problems, "filter.gate_probability")
    assert "(0, 1)" in out_of_range.expected
    assert out_of_range.found == "1 (integer)"

    unknown = problem(problems, "filter.error.east.beta_pers")
    assert unknown.hint == "beta_per_s"
    assert "beta_per_s" in unknown.expected and "sigma_u_m" in unknown.expected
    assert "beta_pers" in unknown.found

    bad_uri = problem(problems, "device.uri")
    assert "device URI" in bad_uri.expected
    assert bad_uri.found.startswith('"serial:"') and "device path" in bad_uri.found

    assert "hex" in problem(problems, "device.setup[1]").expected
    assert "HOST:PORT" in problem(problems, "listen.tcp[0]").expected

    remote = problem(problems, "listen.nmea_tcp[0]")
    assert "allow_remote" in remote.expected and "192.0.2.1" in remote.found

    # one line each, naming file and key
    text = str(ConfigInvalidError(problems))
    assert len(text.splitlines()) == 7
    assert f"{path}: filter.error.east.beta_pers: expected" in text
    assert "(did you mean 'beta_per_s'?)" in text


def test_remote_bind_needs_allow_remote(tmp_path: Path) -> None:
    remote = '[listen]\ntcp = ["0.0.0.0:2948", "[::]:2948", "gps.example:2948"]\n'
    problems = problems_of(write(tmp_path, remote))
    assert {p.key for p in problems} == {"listen.tcp[0]", "listen.tcp[1]", "listen.tcp[2]"}
    allowed = load_config(write(tmp_path, remote + "allow_remote = true\n"))
    assert allowed.listen.tcp_endpoints == (("0.0.0.0", 2948), ("::", 2948), ("gps.example", 2948))
    local = '[listen]\ntcp = ["localhost:1", "127.0.0.2:2", "[::1]:3"]\n'
    assert load_config(write(tmp_path, local)).listen.tcp_endpoints == (
        ("localhost", 1),
        ("127.0.0.2", 2),
        ("::1", 3),
    )


@pytest.mark.parametrize(
    ("text", "key", "expected"),
    [
        ("[frame]\nreanchor_distance_m = 0\n", "frame.reanchor_distance_m", "> 0"),
        ("[frame]\nlat_deg = 91.0\n", "frame.lat_deg", "[-90, 90]"),
        ("[filter]\nreject_streak_reset = 2.5\n", "filter.reject_streak_reset", "an integer"),
        ("[filter]\ngate = 1\n", "filter.gate", "a boolean"),
        ("[filter]\ngate_probability = nan\n", "filter.gate_probability", "a finite number"),
        ("[measurement]\nsigma_v_mps = [0.1, 0.1]\n", "measurement.sigma_v_mps", "3 numbers"),
        ("[measurement]\nsigma_p_m = [0.1, 0, 1]\n", "measurement.sigma_p_m[1]", "> 0"),
        ('[log]\nlevel = "verbose"\n', "log.level", '"debug"'),
        ('[motion]\nmodel = "quasistatic"\n', "motion.model", '"quasi-static"'),
        ("[state]\ndirectory = 'var/lib'\n", "state.directory", "absolute path"),
        ("[listen]\nunix = ['/" + "x" * 120 + "']\n", "listen.unix[0]", "at most 107 bytes"),
        ("[listen]\ntcp = ['::1:2948']\n", "listen.tcp[0]", "HOST:PORT"),
        ("[listen]\ntcp = ['127.0.0.1:65536']\n", "listen.tcp[0]", "HOST:PORT"),
        ("[listen]\nnmea_tcp = ['gps host:1']\n", "listen.nmea_tcp[0]", "HOST:PORT"),
        ("[listen]\ntcp = '127.0.0.1:2948'\n", "listen.tcp", "an array of strings"),
        ("listen = 5\n", "listen", "a table"),
        (
            "[filter.error]\nadaptive_beta_range_per_s = [0.1, 0.01]\n",
            "filter.error.adaptive_beta_range_per_s",
            "low < high",
        ),
        ('[filter.error]\nsource = "learned"\n', "filter.error.source", '"adaptive"'),
        ("[devices]\n", "devices", "a key of the top level"),
        (
            "[filter.error.east]\nfast_tau_s = 0\nfast_sigma_m = 1\n",
            "filter.error.east.fast_tau_s",
            "> 0",
        ),
        (
            "[filter.error.east]\nfast_tau_s = 30\nfast_sigma_m = -1\n",
            "filter.error.east.fast_sigma_m",
            ">= 0",
        ),
        ("[filter.error.up]\nstep_sigma_m = -0.1\n", "filter.error.up.step_sigma_m", ">= 0"),
        ("[filter.error.up]\nfast_order = 3\n", "filter.error.up.fast_order", "[1, 2]"),
        (
            "[filter.error.north]\nstep_sigma_m = 1\nstep_interval_s = 0\n",
            "filter.error.north.step_interval_s",
            "> 0",
        ),
        # a table that is no table (the error components look into it before the checks)
        ("filter = 3\n", "filter", "a table [filter]"),
        ("[filter]\nerror = 3\n", "filter.error", "a table [filter.error]"),
        # checks across keys: a fast part no faster than the slow one, a step size
        (
            "[filter.error.east]\nbeta_per_s = 0.01\nfast_tau_s = 215\nfast_sigma_m = 1\n",
            "filter.error.east.fast_tau_s",
            "shorter than the slow part's 2.146/beta_per_s = 214.6",
        ),
        (
            "[filter.error.north]\nstep_interval_s = 600\n",
            "filter.error.north.step_sigma_m",
            "step_interval_s",
        ),
    ],
)
def test_each_kind_of_error(tmp_path: Path, text: str, key: str, expected: str) -> None:
    (found,) = problems_of(write(tmp_path, text))
    assert found.key == key
    assert expected in found.expected
    assert found.found


def test_unknown_top_level_table_suggests_the_close_one(tmp_path: Path) -> None:
    (found,) = problems_of(write(tmp_path, "[devices]\nuri = 'sim:'\n"))
    assert found.hint == "device"


def test_fixed_frame_needs_its_position(tmp_path: Path) -> None:
    problems = problems_of(write(tmp_path, '[frame]\nreference = "fixed"\nlat_deg = 52.5\n'))
    assert {p.key for p in problems} == {"frame.lon_deg", "frame.alt_m"}
    cfg = load_config(
        write(tmp_path, '[frame]\nreference = "fixed"\nlat_deg = 52.5\nlon_deg = 13\nalt_m = 40\n')
    )
    assert (cfg.frame.lat_deg, cfg.frame.lon_deg, cfg.frame.alt_m) == (52.5, 13.0, 40.0)


def test_paper_velocity_with_alpha_equal_beta_is_refused(tmp_path: Path) -> None:
    beta = ErrorAxisConfig().beta_per_s  # the default error's rate, on every axis
    text = f'[measurement]\nvelocity = "paper"\n[motion]\nalpha_per_s = {beta}\n'
    problems = problems_of(write(tmp_path, text))
    assert {p.key for p in problems} == {"motion.alpha_per_s"}
    assert len(problems) == 3  # one per axis
    # with a Doppler velocity the same rates are fine
    same = load_config(write(tmp_path, f"[motion]\nalpha_per_s = {beta}\n"))
    assert same.motion.alpha_per_s == beta


def test_unreadable_and_malformed_files(tmp_path: Path) -> None:
    missing = problems_of(tmp_path / "absent.toml")
    assert len(missing) == 1 and "readable" in missing[0].expected
    (syntax,) = problems_of(write(tmp_path, "[device]\nuri = \n"))
    assert syntax.file.endswith("markovgps.toml") and "line 2" in syntax.found
    assert load_config(write(tmp_path, "# nothing set\n", "empty.toml")) == DEFAULTS
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"a = '\xff'\n")
    (undecodable,) = problems_of(binary)
    assert "UTF-8" in undecodable.expected


# -- writing ----------------------------------------------------------------------------------


def test_dump_round_trips_and_writes_every_key(tmp_path: Path) -> None:
    assert load_config(write(tmp_path, dump_config(DEFAULTS))) == DEFAULTS
    changed = load_config(
        write(
            tmp_path,
            '[device]\nuri = "tcp://127.0.0.1:5017"\nsetup = ["10 21 10 03", "0a0b"]\n'
            "gps_week = 1800\n"
            '[frame]\nreference = "fixed"\nlat_deg = -33.9\nlon_deg = 151.2\nalt_m = 58.5\n'
            '[motion]\nmodel = "vehicle"\n'
            '[filter.error]\nsource = "calibrated"\n'
            "[filter.error.north]\nbeta_per_s = 0.0123\nsigma_u_m = 0.87\n"
            + "".join(
                ("" if axis == "north" else f"[filter.error.{axis}]\n")
                + "fast_tau_s = 45\nfast_sigma_m = 0.4\nstep_sigma_m = 0.6\n"
                "step_interval_s = 900\n"
                for axis in ("north", "east", "up")
            )
            + '[listen]\nallow_remote = true\ntcp = ["192.0.2.7:2947"]\n'
            'nmea_tcp = ["[::1]:10110"]\n'
            '[log]\nlevel = "debug"\n',
            "changed.toml",
        )
    )
    text = dump_config(changed)
    again = load_config(write(tmp_path, text, "again.toml"))
    assert again == changed
    # complete: every key written but the preset motion model's values, which its name gives
    motion_values = {"motion.alpha_per_s", "motion.sigma_x_mps"}
    assert flat_keys(tomllib.loads(text)) == schema_keys() - motion_values
    assert changed.device.setup_bytes == (b"\x10\x21\x10\x03", b"\x0a\x0b")
    assert isinstance(changed.device.parsed_uri.settings, TcpSettings)


def test_calibrated_error_models_are_written_and_read_back(tmp_path: Path) -> None:
    models = (ErrorModel(0.0122, 1.1), ErrorModel(0.0138, 1.3), ErrorModel(0.0137, 2.9))
    calibrated = cfgmod.with_error_models(DEFAULTS, models)
    cfg = load_config(write(tmp_path, dump_config(calibrated)))
    assert cfg.filter.error.source == "calibrated"
    assert cfgmod.error_models(cfg) == models
    assert dataclasses.replace(cfg, filter=DEFAULTS.filter) == DEFAULTS
    # one GM2 each, as calibrated: the built-in fast part does not come back on reading
    assert cfg.filter.error.axes == calibrated.filter.error.axes
    assert not any(e.has_fast for e in tracker_design(cfg).error)


# -- overrides ----------------------------------------------------------------------------------


def test_listen_override_replaces_the_configured_listeners(tmp_path: Path) -> None:
    sock = str(tmp_path / "gps.sock")
    cfg = apply_overrides(
        DEFAULTS,
        Overrides(listen=("tcp://127.0.0.1:4000", "tcp://[::1]:4001", f"unix:{sock}")),
    )
    assert cfg.listen.tcp_endpoints == (("127.0.0.1", 4000), ("::1", 4001))
    assert cfg.listen.unix == (sock,)
    assert cfg.listen.nmea_tcp == DEFAULTS.listen.nmea_tcp
    only_unix = apply_overrides(DEFAULTS, Overrides(listen=(f"unix:{sock}",)))
    assert only_unix.listen.tcp == ()
    relative = apply_overrides(DEFAULTS, Overrides(listen=("unix:rel.sock",)))
    assert relative.listen.unix == (os.path.abspath("rel.sock"),)


def test_device_and_log_level_overrides() -> None:
    cfg = apply_overrides(
        DEFAULTS, Overrides(device_uri="serial:/dev/ttyUSB3?baud=38400", log_level="debug")
    )
    settings = cfg.device.parsed_uri.settings
    assert isinstance(settings, SerialSettings)
    assert (settings.path, settings.line.baud) == ("/dev/ttyUSB3", 38400)
    assert cfg.log.level == "debug"
    assert apply_overrides(DEFAULTS, Overrides()) == DEFAULTS


def test_bad_overrides_are_all_reported_as_command_line_problems() -> None:
    with pytest.raises(ConfigInvalidError) as caught:
        apply_overrides(
            DEFAULTS,
            Overrides(
                device_uri="serial",
                listen=("udp://127.0.0.1:1", "tcp://0.0.0.0:2948", "tcp://127.0.0.1"),
                log_level="loud",
            ),
        )
    problems = caught.value.problems
    assert all(p.file == cfgmod.COMMAND_LINE for p in problems)
    assert [p.key for p in problems] == [
        "--device",
        "--listen",
        "--listen",
        "--listen",
        "--log-level",
    ]
    assert "allow_remote" in problems[3].expected and "0.0.0.0" in problems[3].found


def test_remote_listen_override_is_allowed_by_the_file(tmp_path: Path) -> None:
    path = write(tmp_path, "[listen]\nallow_remote = true\n")
    cfg = load_daemon_config(path, Overrides(listen=("tcp://0.0.0.0:2948",)))
    assert cfg.listen.tcp_endpoints == (("0.0.0.0", 2948),)


# -- conversions --------------------------------------------------------------------------------


def test_conversions_to_the_core(tmp_path: Path) -> None:
    cfg = load_config(
        write(
            tmp_path,
            '[motion]\nmodel = "vehicle"\n[filter.error.up]\nbeta_per_s = 0.02\nsigma_u_m = 4\n'
            "[measurement]\nsigma_p_m = [0.5, 0.6, 0.7]\nsigma_v_mps = [0.05, 0.06, 0.07]\n"
            "[filter]\ngate = false\noutage_limit_s = 12\n",
        )
    )
    design = cfgmod.bank_design(cfg)
    assert design.n_axes == 3 and design.augmented
    assert design.velocity is VelocityModel.DOPPLER
    up = design.axes[2]
    assert up.error is not None
    assert (up.error.beta_per_s, up.error.sigma_u_m) == (0.02, 4.0)
    assert (up.vehicle.alpha_per_s, up.vehicle.sigma_x_mps) == (0.02, 2.0)
    assert design.axes[0].error is not None
    assert design.axes[0].error.sigma_u_m == DEFAULTS.filter.error.east.sigma_u_m
    assert cfgmod.white_sigmas(cfg) == ((0.5, 0.6, 0.7), (0.05, 0.06, 0.07))
    scaler = cfgmod.gst_scaler(cfg)
    assert scaler.nominal == pytest.approx([0.25, 0.0025, 0.36, 0.0036, 0.49, 0.0049])
    assert scaler.reference_time_s == 600.0
    built = filter_from_config(cfg)
    assert built.settings.gate_probability is None and built.bank.outage_limit_s == 12.0
    assert filter_from_config(DEFAULTS).settings.gate_probability == 0.9999
    static = cfgmod.bank_design(load_config(write(tmp_path, '[motion]\nmodel = "static"\n')))
    assert static.axes[0].vehicle.sigma_x_mps == 0.0  # the core accepts a still antenna


def test_default_device_is_the_real_receiver() -> None:
    settings = DEFAULTS.device.parsed_uri.settings
    assert isinstance(settings, SerialSettings)
    assert settings.path == "/dev/gps-markovgps"


# -- markovgps check-config -----------------------------------------------------------------------


def check_config(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "markovgps.daemon.commands.cli", "check-config", *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def test_check_config_prints_the_resolved_configuration(tmp_path: Path) -> None:
    path = write(tmp_path, "[listen]\nmax_clients = 9\n")
    done = check_config(str(path), "--listen", "tcp://127.0.0.1:4100")
    assert done.returncode == 0, done.stderr
    printed = load_config(write(tmp_path, done.stdout, "printed.toml"))
    assert printed.listen.max_clients == 9
    assert printed.listen.tcp == ("127.0.0.1:4100",)
    assert printed.listen.unix == ()
    assert str(path) in done.stdout.splitlines()[0]
    example = check_config(str(EXAMPLE))
    assert example.returncode == 0, example.stderr
    assert load_config(write(tmp_path, example.stdout, "example.toml")) == DEFAULTS


def test_check_config_exits_78_with_every_problem(tmp_path: Path) -> None:
    path = write(tmp_path, MANY_ERRORS)
    done = check_config(str(path))
    assert done.returncode == 78
    assert done.stdout == ""
    lines = [line for line in done.stderr.splitlines() if line.startswith(f"  {path}: ")]
    assert len(lines) == 7
    assert "7 problems" in done.stderr
    missing = check_config(str(tmp_path / "absent.toml"))
    assert missing.returncode == 78


def test_listen_takes_host_port_as_the_configuration_and_watch_do() -> None:
    cfg = apply_overrides(DEFAULTS, Overrides(listen=("127.0.0.1:4000", "[::1]:4001")))
    assert cfg.listen.tcp_endpoints == (("127.0.0.1", 4000), ("::1", 4001))
    with pytest.raises(ConfigInvalidError) as caught:
        apply_overrides(DEFAULTS, Overrides(listen=("0.0.0.0:2948", "::1:2948")))
    found = {p.key: p for p in caught.value.problems}
    assert set(found) == {"--listen"} and len(caught.value.problems) == 2
    assert "HOST:PORT" in caught.value.problems[0].expected


def test_a_bare_device_path_means_serial() -> None:
    cfg = apply_overrides(DEFAULTS, Overrides(device_uri="/dev/ttyUSB0?baud=4800"))
    assert cfg.device.uri == "serial:/dev/ttyUSB0?baud=4800"
    settings = cfg.device.parsed_uri.settings
    assert isinstance(settings, SerialSettings)
    assert (settings.path, settings.line.baud) == ("/dev/ttyUSB0", 4800)
