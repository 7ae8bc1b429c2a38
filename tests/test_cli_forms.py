"""The command line's common forms: help, flags taking seconds, watch's first words."""

from __future__ import annotations

import argparse

import pytest
from conftest import free_port

from markovgps.daemon.commands import cli


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_every_subcommand_lists_log_level_in_its_help() -> None:
    for name, sub in _subparsers().items():
        assert "--log-level" in sub.format_help(), name


def test_every_flag_that_takes_seconds_ends_in_s() -> None:
    """A flag whose help speaks of seconds is named ``...-s`` (old names kept as aliases)."""
    aliases = {"--duration", "--max-seconds"}  # until the next release
    for name, sub in _subparsers().items():
        for action in sub._actions:
            if "second" not in (action.help or "") or not action.option_strings:
                continue
            long_names = [o for o in action.option_strings if o.startswith("--")]
            assert long_names[0].endswith("-s"), (name, long_names)
            assert set(long_names[1:]) <= aliases, (name, long_names)


def test_watch_says_where_it_is_trying_to_connect(capsys: pytest.CaptureFixture[str]) -> None:
    target = f"127.0.0.1:{free_port()}"
    status = cli.main(["watch", target, "--connect-timeout-s", "0"])
    err = capsys.readouterr().err
    assert status == 1
    first = err.splitlines()[0]
    assert "connecting to" in first and target in first
    assert f"cannot connect to {target}" in err
