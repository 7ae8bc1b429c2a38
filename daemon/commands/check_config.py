"""``markovgps check-config [FILE]``: validate a configuration as the daemon would load it.

Prints the resolved configuration (the file merged over the built-in defaults, with the
``--device``/``--listen`` overrides) as a complete TOML file on stdout and exits 0, or prints
every problem on stderr and exits 78 (EX_CONFIG). Without FILE it resolves as the daemon
does: /etc/markovgps/markovgps.toml when it exists, else the built-in defaults.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from markovgps.daemon.config import (
    EX_CONFIG,
    ConfigInvalidError,
    add_override_arguments,
    dump_config,
    load_daemon_config,
    overrides_from_args,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``markovgps check-config``."""
    parser.add_argument(
        "file",
        nargs="?",
        type=Path,
        default=None,
        help="configuration file (default: /etc/markovgps/markovgps.toml when it exists, "
        "else the built-in defaults)",
    )
    add_override_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Print the resolved configuration (exit 0) or every problem (exit 78)."""
    try:
        cfg = load_daemon_config(args.file, overrides_from_args(args))
    except ConfigInvalidError as err:
        count = len(err.problems)
        print(f"invalid configuration ({count} problem{'s' * (count != 1)}):", file=sys.stderr)
        for problem in err.problems:
            print(f"  {problem}", file=sys.stderr)
        return EX_CONFIG
    sys.stdout.write(f"# markovgps configuration, resolved from {cfg.loaded_from}\n")
    sys.stdout.write(dump_config(cfg))
    return 0
