"""One progress line on stderr for the commands that run for more than a moment.

``replay``, ``calibrate``, ``simulate`` and ``record`` show how far they are on one status
line, rewritten in place at most every :data:`INTERVAL_S`, and only when the stream is a
terminal (a pipe or a log file gets nothing, so their output stays clean). Where the size of
the job is known the line shows a percentage and the time left (ETA, from the rate so far);
where it is not, the count so far and its rate. :meth:`Progress.done` clears the line.

A hand-written line rather than tqdm or rich: the four commands need a percentage, an ETA, a
count and a rate on one line (some 60 lines here), not another dependency in the daemon's
install.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Iterator
from typing import TextIO, TypeVar

T = TypeVar("T")

#: The line is rewritten at most this often (s).
INTERVAL_S = 0.25


def _duration(seconds: float) -> str:
    """``h:mm:ss`` (or ``m:ss``) of a non-negative number of seconds."""
    s = max(0, round(seconds))
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """The status line of ``label`` on ``stream`` (see the module docstring).

    ``unit`` names what is counted (epochs, seeds, bytes). ``clock`` is injectable for tests.
    """

    def __init__(
        self,
        label: str,
        stream: TextIO,
        *,
        unit: str = "epochs",
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.label = label
        self.unit = unit
        self.stream = stream
        self.active = stream.isatty()
        self._clock = clock
        self._start_s = clock()
        self._last_s = -math.inf

    def due(self) -> bool:
        """True when the line would be rewritten now (a terminal, and the interval passed)."""
        return self.active and self._clock() - self._last_s >= INTERVAL_S

    def update(self, count: int, fraction: float | None = None, detail: str = "") -> None:
        """``count`` units done; ``fraction`` (0..1) of the whole job when it is known."""
        if not self.due():
            return
        now = self._clock()
        self._last_s = now
        elapsed_s = now - self._start_s
        if fraction is not None and 0.0 < fraction <= 1.0:
            eta = _duration(elapsed_s * (1.0 - fraction) / fraction)
            text = f"{100.0 * fraction:3.0f}% ({count} {self.unit}), ETA {eta}"
        else:
            rate = count / elapsed_s if elapsed_s > 0.0 else 0.0
            text = f"{count} {self.unit}, {rate:.0f}/s"
        self.show(f"{text}{', ' + detail if detail else ''}")

    def show(self, text: str) -> None:
        """Replace the line by ``label: text`` (a stage's name, say)."""
        if self.active:
            self.stream.write(f"\r\x1b[K{self.label}: {text}")
            self.stream.flush()

    def track(
        self,
        items: Iterable[T],
        fraction: Callable[[], float | None] | None = None,
        detail: Callable[[T], str] | None = None,
    ) -> Iterator[T]:
        """``items`` passed through, counted; ``fraction()`` the share done, when known, and
        ``detail(item)`` a note on the latest item (both asked only when the line is due)."""
        for count, item in enumerate(items, 1):
            if self.due():
                share = fraction() if fraction is not None else None
                self.update(count, share, detail(item) if detail is not None else "")
            yield item
        self.done()

    def done(self) -> None:
        """Clear the line."""
        if self.active:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
