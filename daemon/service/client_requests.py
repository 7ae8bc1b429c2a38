"""gpsd client requests: splitting a request line into commands and a client's WATCH policy.

A line is looked at only when it starts with ``?`` (gpsd ignores anything else). It may hold
several commands, ``?NAME;`` or ``?NAME={json}`` with an optional ``;``, whitespace between.
Commands are matched case-sensitively in gpsd's order (``?DEVICES`` before ``?DEVICE``).
Anything unrecognised ends the line with an ``Unrecognized request`` error.

:func:`apply_watch` implements gpsd's defaults for ``?WATCH={...}``: ``enable`` is true when
missing, ``json``/``nmea``/``raw`` keep their previous values, ``scaled``/``timing``/
``split24``/``pps`` reset to false and ``device`` is cleared. Unknown members are ignored;
members of the wrong type make the whole request invalid (gpsd's JSON parser is strict about
types). ``markovgps`` (our own, ignored by gpsd) switches the MARKOVGPS extension objects.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from dataclasses import dataclass

COMMANDS = ("?DEVICES", "?WATCH", "?DEVICE", "?POLL", "?VERSION")
_ECHO_MAX_CHARS = 80  # how much of an unrecognised request the ERROR repeats


@dataclass(frozen=True, slots=True)
class Command:
    """One parsed command: ``name`` without the ``?``; ``argument`` is the JSON text or None."""

    name: str
    argument: Mapping[str, object] | None = None


@dataclass(frozen=True, slots=True)
class BadCommand:
    """A command that cannot be carried out; ``message`` is the ERROR text to send.

    ``name`` is the command it was meant to be, when that much was recognised.
    """

    message: str
    name: str | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class WatchPolicy:
    """What a client asked to receive (gpsd's per-client policy, plus ``markovgps``)."""

    enable: bool = False
    json: bool = False
    nmea: bool = False
    raw: int = 0
    scaled: bool = False
    timing: bool = False
    split24: bool = False
    pps: bool = False
    device: str | None = None
    markovgps: bool = True

    def wants_device(self, path: str | None) -> bool:
        """True when objects of device ``path`` pass this client's device filter."""
        return not self.device or path is None or path == self.device


def parse_line(line: str) -> list[Command | BadCommand]:
    """The commands on one request line (without its line ending); [] when it is ignored."""
    result: list[Command | BadCommand] = []
    rest = line.strip()
    if not rest.startswith("?"):
        return result
    decoder = json.JSONDecoder()
    while rest:
        name = next((c for c in COMMANDS if rest.startswith(c)), None)
        after = rest[len(name) :] if name else ""
        if name is None or not (after == "" or after[0] in ";="):
            result.append(BadCommand(f"Unrecognized request '{rest[:_ECHO_MAX_CHARS]}'"))
            break
        if after.startswith("="):
            try:
                argument, end = decoder.raw_decode(after, 1)
            except json.JSONDecodeError as err:
                result.append(BadCommand(f"Invalid {name[1:]}: {err.msg}", name[1:]))
                break
            if not isinstance(argument, dict):
                message = f"Invalid {name[1:]}: argument is not an object"
                result.append(BadCommand(message, name[1:]))
                break
            result.append(Command(name[1:], argument))
            after = after[end:]
        else:
            result.append(Command(name[1:]))
        rest = after.lstrip("; \t")
    return result


def is_complete_request(text: str) -> bool:
    """True when ``text``, received without a line ending, is a whole request all the same.

    gpsd treats what one read returns as a complete request, and some clients (gps3) send
    ``?WATCH={...}`` with neither ``;`` nor a newline. We answer such text once it parses
    to commands that end in ``;`` or a closed JSON object; a request cut in the middle (an
    open object, a partial name) still waits for the rest.
    """
    stripped = text.strip()
    if not stripped.startswith("?") or stripped[-1] not in ";}":
        return False
    commands = parse_line(stripped)
    return bool(commands) and not any(isinstance(c, BadCommand) for c in commands)


_BOOL_MEMBERS = ("enable", "json", "nmea", "scaled", "timing", "split24", "pps", "markovgps")
_RESET_MEMBERS = ("scaled", "timing", "split24", "pps")


def apply_watch(policy: WatchPolicy, argument: Mapping[str, object]) -> WatchPolicy | str:
    """The policy after ``?WATCH=argument``, or the text of the ERROR when it is invalid."""
    cls = argument.get("class", "WATCH")
    if cls != "WATCH":
        return f"Invalid WATCH: class is {cls!r}, expected 'WATCH'"
    changes: dict[str, object] = dict.fromkeys(_RESET_MEMBERS, False)
    changes.update(enable=True, device=None)
    for name in _BOOL_MEMBERS:
        if name in argument:
            value = argument[name]
            if not isinstance(value, bool):
                return f"Invalid WATCH: {name} must be true or false"
            changes[name] = value
    if "raw" in argument:
        raw = argument["raw"]
        if isinstance(raw, bool) or not isinstance(raw, int) or not 0 <= raw <= 2:
            return "Invalid WATCH: raw must be 0, 1 or 2"
        changes["raw"] = raw
    if "device" in argument:
        device = argument["device"]
        if not isinstance(device, str):
            return "Invalid WATCH: device must be a string"
        changes["device"] = device or None
    return dataclasses.replace(policy, **changes)  # type: ignore[arg-type]


DEVICE_SETTINGS = ("bps", "parity", "stopbits", "native", "cycle", "hexdata", "flags")


def device_request_path(argument: Mapping[str, object]) -> str | None:
    """The ``path`` a ``?DEVICE={...}`` names (``None`` when absent)."""
    path = argument.get("path")
    return path if isinstance(path, str) and path else None


def is_device_change(argument: Mapping[str, object]) -> bool:
    """True when a ``?DEVICE={...}`` tries to change a device setting (we never do)."""
    return any(name in argument for name in DEVICE_SETTINGS)
