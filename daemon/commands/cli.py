"""The ``markovgps`` command line: one entry point, one module per subcommand.

Each subcommand lives in its own module under ``markovgps.daemon`` and offers
``add_arguments(parser)`` and ``run(args) -> int`` (the exit status). Modules are
imported when the parser is built; heavy imports (scipy, matplotlib) belong
inside ``run`` so that ``markovgps --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence
from typing import Protocol, cast

# name -> (module, one-line help). Keep in the order a user meets them.
_CMD = "markovgps.daemon.commands."
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": (_CMD + "simulate", "compare filters on simulated sessions"),
    "record": (_CMD + "record", "record a receiver's raw bytes for replay"),
    "calibrate": (
        "markovgps.daemon.commands.calibrate.command",
        "error analysis of a static session",
    ),
    "decode": (
        "markovgps.daemon.commands.decode",
        "print a recorded file's epochs as gpsd TPV JSON",
    ),
    "replay": (
        "markovgps.daemon.commands.replay.command",
        "filter (and smooth) a recorded session offline",
    ),
    "evaluate": (
        "markovgps.daemon.commands.evaluate.command",
        "score a session's raw, filtered and smoothed fixes against a truth",
    ),
    "check-config": (
        "markovgps.daemon.commands.check_config",
        "validate and print a configuration",
    ),
    "run": (_CMD + "run", "run the daemon (the same as markovgpsd)"),
    "watch": (_CMD + "watch", "print the smoothed fixes a daemon serves"),
}


LOG_LEVELS = ("debug", "info", "warning", "error")


class _Command(Protocol):
    def add_arguments(self, parser: argparse.ArgumentParser) -> None: ...

    def run(self, args: argparse.Namespace) -> int: ...


def build_parser() -> argparse.ArgumentParser:
    """The full parser, with one subparser per entry of :data:`COMMANDS`."""
    parser = argparse.ArgumentParser(
        prog="markovgps",
        description="GPS receiver daemon with Gauss-Markov error filtering (gpsd JSON protocol).",
    )
    parser.add_argument(
        "--log-level",
        default=None,
        choices=LOG_LEVELS,
        help="logging threshold (default: info, or the daemon's configured level)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module_name, help_text) in COMMANDS.items():
        module = cast(_Command, importlib.import_module(module_name))
        sp = sub.add_parser(name, help=help_text, description=help_text)
        sp.add_argument(  # also after the subcommand: markovgpsd --log-level debug
            "--log-level",
            choices=LOG_LEVELS,
            default=argparse.SUPPRESS,
            help="logging threshold (default: info, or the daemon's configured level)",
        )
        module.add_arguments(sp)
        sp.set_defaults(_module=module)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``markovgps``; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=getattr(logging, str(args.log_level or "info").upper()),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    module = cast(_Command, args._module)
    try:
        return module.run(args)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # `markovgps decode ... | head`: the reader went away; not an error.
        return 0


def main_daemon(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``markovgpsd``: the same as ``markovgps run``."""
    rest = list(sys.argv[1:] if argv is None else argv)
    return main(["run", *rest])


if __name__ == "__main__":
    sys.exit(main())
