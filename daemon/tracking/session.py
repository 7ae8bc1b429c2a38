"""What a session argument names: a recorded file or a device URI, as a source.

Every command that takes a SESSION (decode, replay, calibrate, evaluate) resolves it here:
an existing file is replayed (``replay:PATH``), a URI is taken as it is; replays and the
simulator run unpaced (``speed=inf``), as fast as the commands can go.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from markovgps.core.errors import MarkovGpsError
from markovgps.drivers.sources import open_source
from markovgps.drivers.sources.base import ByteSource, EpochSource
from markovgps.drivers.sources.uri import DeviceUri, ReplaySettings, SimSettings, parse


def session_uri(session: str) -> DeviceUri:
    """The URI of SESSION: an existing file is replayed; replays and sims run unpaced.

    Raises UriError for a bad URI, MarkovGpsError for a missing file.
    """
    path = Path(session)
    if path.exists():
        return DeviceUri("replay", f"replay:{path}", ReplaySettings(str(path), speed=math.inf))
    if ":" not in session:
        raise MarkovGpsError(f"{session}: no such file (and not a device URI)")
    uri = parse(session)
    s = uri.settings
    if isinstance(s, ReplaySettings | SimSettings):
        uri = dataclasses.replace(uri, settings=dataclasses.replace(s, speed=math.inf))
    return uri


def never_ends(uri: DeviceUri) -> bool:
    """True for the simulator and a replay that loops forever."""
    s = uri.settings
    return isinstance(s, SimSettings) or (isinstance(s, ReplaySettings) and s.loop is None)


def open_session(session: str) -> ByteSource | EpochSource:
    """The (unopened) source of SESSION (see :func:`session_uri` for the errors)."""
    return open_source(session_uri(session))
