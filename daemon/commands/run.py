"""``markovgps run`` (and ``markovgpsd``): the daemon.

Exit status: 0 after SIGTERM/SIGINT, 78 (EX_CONFIG) for an invalid
configuration (systemd's RestartPreventExitStatus=78 then stops retrying).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys

from markovgps.core.errors import ConfigError
from markovgps.daemon.config import (
    EX_CONFIG,
    add_config_arguments,
    load_daemon_config,
    overrides_from_args,
    resolve_config_path,
)
from markovgps.daemon.service.service import Service


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--config FILE``, ``--device URI``, ``--listen ADDRESS`` (repeatable)."""
    add_config_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Load the configuration and serve until stopped."""
    overrides = overrides_from_args(args, getattr(args, "log_level", None))
    try:
        cfg = load_daemon_config(args.config, overrides)
    except ConfigError as exc:
        print(f"markovgps: {exc}", file=sys.stderr)
        return EX_CONFIG
    logging.getLogger().setLevel(cfg.log.level.value.upper())
    service = Service(cfg, config_path=resolve_config_path(args.config), overrides=overrides)
    return asyncio.run(service.run())
