"""What a session argument names: recorded files or a device URI, as a source.

Every command that takes a SESSION (decode, replay, calibrate, evaluate) resolves it here:
existing files are replayed (``replay:PATH``; several files, or a glob, as one session: the
parts of a rotated recording), a URI is taken as it is (a bare ``/dev/`` path is a serial
device); replays and the simulator run unpaced (``speed=inf``), as fast as the commands can
go.
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import math
from collections.abc import Sequence
from pathlib import Path

from markovgps.core.errors import MarkovGpsError
from markovgps.drivers.sources import open_source
from markovgps.drivers.sources.base import ByteSource, EpochSource
from markovgps.drivers.sources.uri import (
    DEVICE_FOLDER,
    DeviceUri,
    ReplaySettings,
    SimSettings,
    parse,
)


def session_files(sessions: Sequence[str]) -> list[str] | None:
    """The files SESSION... names, globs expanded (each sorted by name), or None when it is
    one device URI. Raises MarkovGpsError for a name that is neither."""
    if len(sessions) == 1:
        name = sessions[0]
        uri_like = ":" in name or name.startswith(DEVICE_FOLDER)  # sim:?seed=1, /dev/ttyUSB0
        if uri_like and not Path(name).is_file() and not glob.glob(name):
            return None
    files: list[str] = []
    for name in sessions:
        matches = sorted(glob.glob(name)) if glob.has_magic(name) else [name]
        if not matches:
            raise MarkovGpsError(f"{name}: no file matches")
        for match in matches:
            if not Path(match).is_file():
                raise MarkovGpsError(f"{match}: no such file (and not a device URI)")
            files.append(match)
    return files


def session_uri(session: str | Sequence[str], nav: str | None = None) -> DeviceUri:
    """The URI of SESSION...: existing files are replayed (several: as one session, in the
    order given, globs sorted); replays and sims run unpaced. ``nav`` is the navigation file
    of a RINEX observation file (``--nav``; without it one beside the file is looked for).

    Raises UriError for a bad URI, MarkovGpsError for a missing file.
    """
    sessions = [session] if isinstance(session, str) else list(session)
    files = session_files(sessions)
    if nav is not None and not Path(nav).is_file():
        raise MarkovGpsError(f"--nav {nav}: no such file")
    if files is not None:
        settings = ReplaySettings(
            files[0], speed=math.inf, more_paths=tuple(files[1:]), nav_path=nav
        )
        parts = f" (and {len(files) - 1} more parts)" if len(files) > 1 else ""
        return DeviceUri("replay", f"replay:{files[0]}{parts}", settings)
    uri = parse(sessions[0])
    s = uri.settings
    if nav is not None:
        if not isinstance(s, ReplaySettings):
            raise MarkovGpsError(f"--nav {nav}: only a replayed RINEX file takes a navigation file")
        s = dataclasses.replace(s, nav_path=nav)
    if isinstance(s, ReplaySettings | SimSettings):
        uri = dataclasses.replace(uri, settings=dataclasses.replace(s, speed=math.inf))
    return uri


def never_ends(uri: DeviceUri) -> bool:
    """True for the simulator and a replay that loops forever."""
    s = uri.settings
    return isinstance(s, SimSettings) or (isinstance(s, ReplaySettings) and s.loop is None)


def open_session(session: str | Sequence[str], nav: str | None = None) -> ByteSource | EpochSource:
    """The (unopened) source of SESSION... (see :func:`session_uri` for the errors)."""
    return open_source(session_uri(session, nav))


def add_nav_argument(parser: argparse.ArgumentParser) -> None:
    """``--nav FILE``: a RINEX observation file's navigation file (GPS ephemerides)."""
    parser.add_argument(
        "--nav",
        metavar="FILE",
        default=None,
        help="the navigation file of a RINEX observation file (default: one beside it with "
        "the conventional name)",
    )
