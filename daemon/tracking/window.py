"""A time window of a session: ``--start`` and ``--end`` of evaluate, replay and calibrate.

A bound is an ISO 8601 time (``2019-01-10T06:00:00Z``; UTC unless it names its zone) or a
UTC time of day ``HH:MM`` or ``HH:MM:SS[.s]``, resolved on the date (UTC) of the session's
first dated epoch. The window is half open, [start, end): an epoch at exactly ``end`` is
outside, so ``--end 06:00`` and ``--start 06:00`` cut a session into two parts that share
no epoch. An end given as a time of day that is not after a start given as one lies on the
next day (a window across midnight). Epochs without a time are outside a window that has a
bound, and inside one that has none.
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
import re
from dataclasses import dataclass

from markovgps.core.errors import ConfigError

DAY_S = 86_400.0
_TIME_OF_DAY = re.compile(r"^(\d{1,2}):(\d{2})(?::(\d{2}(?:\.\d*)?))?$")


@dataclass(frozen=True, slots=True)
class TimeBound:
    """One bound: ``posix_s`` (an absolute time, POSIX UTC seconds) or ``time_of_day_s``
    (seconds after 00:00 UTC of the session's date); exactly one is set."""

    text: str
    posix_s: float | None = None
    time_of_day_s: float | None = None

    def resolve(self, session_time_s: float) -> float:
        """POSIX seconds of the bound for a session whose first epoch is at ``session_time_s``."""
        if self.posix_s is not None:
            return self.posix_s
        assert self.time_of_day_s is not None
        return math.floor(session_time_s / DAY_S) * DAY_S + self.time_of_day_s


def parse_time_bound(text: str) -> TimeBound:
    """The bound ``text`` names (see the module docstring); ConfigError when it is neither
    a time of day nor an ISO time."""
    value = text.strip()
    match = _TIME_OF_DAY.match(value)
    if match:
        hours, minutes = int(match.group(1)), int(match.group(2))
        seconds = float(match.group(3) or 0.0)
        if hours > 23 or minutes > 59 or seconds >= 60.0:
            raise ConfigError(f"time {text!r}: hours 0-23, minutes and seconds 0-59")
        return TimeBound(value, time_of_day_s=hours * 3600.0 + minutes * 60.0 + seconds)
    try:
        when = dt.datetime.fromisoformat(value.replace("Z", "+00:00"))
    except ValueError:
        raise ConfigError(
            f"time {text!r}: expected a UTC time of day HH:MM[:SS] or an ISO time "
            "(2019-01-10T06:00:00Z)"
        ) from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=dt.UTC)
    return TimeBound(value, posix_s=when.timestamp())


@dataclass(frozen=True, slots=True)
class TimeWindow:
    """[start, end) of a session; either bound may be absent (open)."""

    start: TimeBound | None = None
    end: TimeBound | None = None

    @property
    def bounded(self) -> bool:
        return self.start is not None or self.end is not None

    def resolve(self, session_time_s: float) -> tuple[float, float]:
        """(start_s, end_s) POSIX seconds (-inf / inf when open) for a session whose first
        dated epoch is at ``session_time_s``."""
        start = -math.inf if self.start is None else self.start.resolve(session_time_s)
        end = math.inf if self.end is None else self.end.resolve(session_time_s)
        if (
            self.start is not None
            and self.end is not None
            and self.start.time_of_day_s is not None
            and self.end.time_of_day_s is not None
            and end <= start
        ):
            end += DAY_S
        return start, end

    def describe(self) -> str:
        """``[start, end)`` as given, for reports."""
        a = "start" if self.start is None else self.start.text
        b = "end" if self.end is None else self.end.text
        return f"[{a}, {b})"


class WindowCut:
    """Decides epoch by epoch whether a time lies in ``window``; the window is resolved at
    the first time it is given (the session's first dated epoch)."""

    def __init__(self, window: TimeWindow) -> None:
        self.window = window
        self.bounds_s: tuple[float, float] | None = None
        self.before = 0  # epochs before the start
        self.after = 0  # epochs at or after the end
        self.undated = 0  # epochs without a time, left out of a bounded window

    def keeps(self, time_s: float | None) -> bool:
        """True when an epoch at ``time_s`` lies in the window (and counts the others)."""
        if not self.window.bounded:
            return True
        if time_s is None:
            self.undated += 1
            return False
        if self.bounds_s is None:
            self.bounds_s = self.window.resolve(time_s)
        start_s, end_s = self.bounds_s
        if time_s < start_s:
            self.before += 1
            return False
        if time_s >= end_s:
            self.after += 1
            return False
        return True

    def past_end(self, time_s: float | None) -> bool:
        """True once ``time_s`` is at or after the window's end (a reader may stop there)."""
        return self.bounds_s is not None and time_s is not None and time_s >= self.bounds_s[1]


def _bound_argument(text: str) -> TimeBound:
    try:
        return parse_time_bound(text)
    except ConfigError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_window_arguments(parser: argparse.ArgumentParser) -> None:
    """``--start`` and ``--end`` (see the module docstring); read them with :func:`window_of`."""
    help_text = "UTC time of day HH:MM[:SS] on the session's date, or an ISO time"
    parser.add_argument(
        "--start", type=_bound_argument, default=None, metavar="TIME", help=f"from: {help_text}"
    )
    parser.add_argument(
        "--end",
        type=_bound_argument,
        default=None,
        metavar="TIME",
        help=f"until (exclusive): {help_text}",
    )


def window_of(args: argparse.Namespace) -> TimeWindow:
    """The window of parsed ``--start`` / ``--end`` arguments."""
    return TimeWindow(getattr(args, "start", None), getattr(args, "end", None))
