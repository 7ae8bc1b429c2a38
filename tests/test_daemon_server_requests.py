"""Request-line parsing and the WATCH policy rules (gpsd's semantics)."""

from __future__ import annotations

import json

from hypothesis import given, settings
from hypothesis import strategies as st

from markovgps.daemon.service.client_requests import (
    BadCommand,
    Command,
    WatchPolicy,
    apply_watch,
    is_complete_request,
    is_device_change,
    parse_line,
)


def test_several_commands_on_one_line() -> None:
    commands = parse_line('?WATCH={"enable":true,"json":true};?POLL; ?VERSION;?DEVICES')
    assert commands == [
        Command("WATCH", {"enable": True, "json": True}),
        Command("POLL"),
        Command("VERSION"),
        Command("DEVICES"),
    ]
    # the ';' after a JSON argument is optional
    assert parse_line('?WATCH={"enable":false}?POLL;') == [
        Command("WATCH", {"enable": False}),
        Command("POLL"),
    ]


def test_prefixes_case_and_ignored_lines() -> None:
    assert parse_line("?DEVICE;") == [Command("DEVICE")]
    assert parse_line('?DEVICE={"path":"/dev/x"}') == [Command("DEVICE", {"path": "/dev/x"})]
    assert parse_line("?DEVICESX;") == [BadCommand("Unrecognized request '?DEVICESX;'")]
    assert parse_line("?watch;") == [BadCommand("Unrecognized request '?watch;'")]
    assert parse_line("?POLL;junk") == [
        Command("POLL"),
        BadCommand("Unrecognized request 'junk'"),
    ]
    for ignored in ("", "   ", "WATCH", '{"class":"WATCH"}', "\x00?POLL;"):
        assert parse_line(ignored) == []


def test_bad_arguments() -> None:
    (bad,) = parse_line('?WATCH={"enable":tr')
    assert isinstance(bad, BadCommand) and bad.name == "WATCH"
    assert bad.message.startswith("Invalid WATCH: ")
    (bad,) = parse_line("?WATCH=[1,2]")
    assert isinstance(bad, BadCommand) and bad.message.startswith("Invalid WATCH")
    long_request = "?" + "X" * 500
    (bad,) = parse_line(long_request)
    assert isinstance(bad, BadCommand) and len(bad.message) < 120


def test_watch_policy_rules() -> None:
    start = WatchPolicy()
    p1 = apply_watch(start, {"json": True, "pps": True, "device": "/dev/x", "future": 1})
    assert isinstance(p1, WatchPolicy)
    assert (p1.enable, p1.json, p1.pps, p1.device) == (True, True, True, "/dev/x")
    p2 = apply_watch(p1, {"raw": 2})
    assert isinstance(p2, WatchPolicy)
    assert (p2.enable, p2.json, p2.raw, p2.pps, p2.device) == (True, True, 2, False, None)
    assert (
        apply_watch(p2, {"class": "DEVICE"}) == "Invalid WATCH: class is 'DEVICE', expected 'WATCH'"
    )
    assert apply_watch(p2, {"json": 1}) == "Invalid WATCH: json must be true or false"
    assert apply_watch(p2, {"raw": True}) == "Invalid WATCH: raw must be 0, 1 or 2"
    assert apply_watch(p2, {"raw": 3}) == "Invalid WATCH: raw must be 0, 1 or 2"
    assert apply_watch(p2, {"device": 5}) == "Invalid WATCH: device must be a string"
    off = apply_watch(p2, {"markovgps": False})
    assert isinstance(off, WatchPolicy) and not off.markovgps
    assert off.wants_device("/dev/a") and off.wants_device(None)
    assert not p1.wants_device("/dev/a") and p1.wants_device("/dev/x")


def test_device_change_detection() -> None:
    assert not is_device_change({"path": "/dev/x", "class": "DEVICE"})
    assert is_device_change({"path": "/dev/x", "bps": 4800})
    assert is_device_change({"hexdata": "00"})


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3)
    ),
    max_leaves=10,
)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=120))
def test_parse_line_never_raises(line: str) -> None:
    for command in parse_line("?" + line):
        assert isinstance(command, Command | BadCommand)


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.sampled_from(["enable", "json", "nmea", "raw", "device", "class",
                                        "pps", "markovgps", "x"]), json_values))  # fmt: skip
def test_apply_watch_accepts_or_explains(argument: dict[str, object]) -> None:
    result = apply_watch(WatchPolicy(), argument)
    assert isinstance(result, WatchPolicy) or result.startswith("Invalid WATCH: ")
    line = "?WATCH=" + json.dumps(argument)
    assert all(isinstance(c, Command | BadCommand) for c in parse_line(line))


def test_a_request_without_a_line_end_is_complete_when_it_parses() -> None:
    # gps3 sends ?WATCH={...} with neither ";" nor a newline (gpsd answers what one read gave)
    assert is_complete_request('?WATCH={"enable":true,"json":true}')
    assert is_complete_request("?POLL;")
    assert is_complete_request('?WATCH={"enable":true};?POLL;')
    for partial in ('?WATCH={"enable":true,"js', "?POL", "?WATCH=", "?DEVICES", "", "junk;"):
        assert not is_complete_request(partial), partial
