"""Reassembly of paged DCOL messages (0x57 RAWDATA and 0x40 GENOUT).

A long record is cut at arbitrary byte boundaries into pages that share a
reply/transmission number. :class:`PageAssembler` collects pages per
``(kind, reply)`` key, in any order, and returns the joined payload once every
page is present. It tolerates:

* out-of-order pages (kept, counted);
* duplicate pages (an identical copy of a page already held, or of a page of a
  message completed recently, is dropped and counted);
* a missing page (the partial message is dropped, counted as incomplete, when it
  is older than ``max_age_s`` by receive time or when ``max_pending`` newer
  messages have started);
* pages of a new reply before the old one completes (several partials are kept);
* a reply number reused with other content (the stale partial is dropped).

Memory is bounded: at most ``max_pending`` partial and ``max_pending``
remembered complete messages, each at most 256 pages of at most 255 bytes.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

PageKey = tuple[int, int]  # (message kind, reply/transmission number)


@dataclass(slots=True)
class _Partial:
    total: int
    first_rx_s: float | None
    pages: dict[int, bytes] = field(default_factory=dict)


class PageAssembler:
    """Joins pages ``0..total-1`` of each message; see the module docstring."""

    def __init__(self, max_pending: int = 4, max_age_s: float = 5.0) -> None:
        self._max_pending = max_pending
        self._max_age_s = max_age_s
        self._partials: OrderedDict[PageKey, _Partial] = OrderedDict()
        self._completed: OrderedDict[PageKey, tuple[bytes, ...]] = OrderedDict()
        self.duplicate_pages = 0
        self.out_of_order_pages = 0
        self.incomplete_messages = 0

    def add(
        self, key: PageKey, page: int, total: int, chunk: bytes, rx_time_s: float | None
    ) -> bytes | None:
        """Take page ``page`` (0-based) of ``total``; the whole payload when complete."""
        self._expire(rx_time_s)
        done = self._completed.get(key)
        if done is not None and len(done) == total and done[page] == chunk:
            self.duplicate_pages += 1
            return None
        partial = self._partials.get(key)
        if partial is not None and (
            partial.total != total or partial.pages.get(page, chunk) != chunk
        ):
            self._drop(key)  # the reply number was reused for another message
            partial = None
        if partial is None:
            if total == 1:
                self._remember(key, (chunk,))
                return chunk
            while len(self._partials) >= self._max_pending:
                self._drop(next(iter(self._partials)))
            partial = _Partial(total=total, first_rx_s=rx_time_s)
            self._partials[key] = partial
        elif page in partial.pages:
            self.duplicate_pages += 1
            return None
        elif page < max(partial.pages):
            self.out_of_order_pages += 1
        partial.pages[page] = chunk
        if len(partial.pages) < total:
            return None
        del self._partials[key]
        chunks = tuple(partial.pages[i] for i in range(total))
        self._remember(key, chunks)
        return b"".join(chunks)

    @property
    def pending(self) -> int:
        """Number of partial messages held."""
        return len(self._partials)

    def _drop(self, key: PageKey) -> None:
        del self._partials[key]
        self.incomplete_messages += 1

    def _remember(self, key: PageKey, chunks: tuple[bytes, ...]) -> None:
        self._completed.pop(key, None)
        self._completed[key] = chunks
        while len(self._completed) > self._max_pending:
            self._completed.popitem(last=False)

    def _expire(self, rx_time_s: float | None) -> None:
        if rx_time_s is None:
            return
        stale = [
            key
            for key, partial in self._partials.items()
            if partial.first_rx_s is not None and rx_time_s - partial.first_rx_s > self._max_age_s
        ]
        for key in stale:
            self._drop(key)
