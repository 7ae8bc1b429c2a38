"""The filter's recorded steps for ``replay --smooth``, held as columns, not as objects.

A day at 1 Hz is 86,400 :class:`~markovgps.daemon.tracking.fix.FilterStep` s. Held as
objects, each costs its dataclass, two small arrays (z, r), a
:class:`~markovgps.core.tracker.TrackerForward` and its packed array: about 1.7 kB, of which
about 1.1 kB are numbers. :class:`StepLog` copies each step's numbers into preallocated
float64 blocks of :data:`CHUNK_STEPS` rows (dt, z, r, then the tracker's packed forward pass)
and its flags, frame and transition into a small int32 block (the frame and Phi by index
into lists of the distinct objects: the tracker's transition is cached, so a session has
few). Nothing is rounded: every value is stored as the float64 it was.

It is a ``Sequence[FilterStep]`` (a step is rebuilt on indexing), and hands the smoother
whole columns over a range of steps (:meth:`StepLog.numbers`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TypeVar, overload

import numpy as np
from numpy.typing import NDArray

from markovgps.core.errors import MarkovGpsError
from markovgps.core.frames import LocalFrame
from markovgps.core.tracker import TrackerForward
from markovgps.daemon.tracking.fix import FilterStep

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int32]
_T = TypeVar("_T")
_D = TypeVar("_D", bound=np.generic)

#: rows per preallocated block (a block of a 5-state-per-axis tracker's steps: about 4.5 MB)
CHUNK_STEPS = 4096
#: float64 columns before the packed forward pass: dt_s, z (6), r (6)
DT, Z, R, PACKED = 0, slice(1, 7), slice(7, 13), 13
#: int32 columns: flags, frame index (-1: None), Phi index (-1: no forward pass)
FLAGS, FRAME, PHI = 0, 1, 2
ACCEPTED, RESTART, ERROR_RESET, REINITIALISED = 1, 2, 4, 8


class StepLog(Sequence[FilterStep]):
    """Recorded steps as columns (see the module docstring). :meth:`append` is the filter's
    ``on_step`` hook. The tracker's forward pass has the same layout (``sizes``) at every
    step, or none at all (the Kalman bank)."""

    def __init__(self, steps: Iterable[FilterStep] = ()) -> None:
        self._count = 0
        self._numbers: list[FloatArray] = []
        self._ints: list[IntArray] = []
        self._frames: list[LocalFrame] = []
        self._phis: list[FloatArray] = []
        self._known: dict[int, int] = {}  # id() of a held frame or Phi -> its index
        self.sizes: tuple[int, ...] | None = None  # the forward pass's per-axis block sizes
        self._width: int | None = None  # packed forward pass length (0: none)
        for step in steps:
            self.append(step)

    def __len__(self) -> int:
        return self._count

    @property
    def has_forward(self) -> bool:
        """True when the steps carry the tracker's forward pass."""
        return bool(self._width)

    def append(self, step: FilterStep) -> None:
        """Copy ``step``'s numbers in (raises MarkovGpsError when its forward pass has
        another layout than the first step's)."""
        fwd = step.forward
        width = 0 if fwd is None else fwd.packed.shape[0]
        if self._width is None:
            self._width = width
            self.sizes = None if fwd is None else fwd.sizes
        elif width != self._width or (fwd is not None and fwd.sizes != self.sizes):
            raise MarkovGpsError("the filter's forward pass changed layout within a session")
        row = self._count % CHUNK_STEPS
        if row == 0:
            self._numbers.append(np.empty((CHUNK_STEPS, PACKED + width)))
            self._ints.append(np.empty((CHUNK_STEPS, 3), dtype=np.int32))
        numbers, ints = self._numbers[-1][row], self._ints[-1][row]
        numbers[DT], numbers[Z], numbers[R] = step.dt_s, step.z, step.r
        flags = ACCEPTED * step.accepted | RESTART * step.restart
        if fwd is not None:
            numbers[PACKED:] = fwd.packed
            flags |= ERROR_RESET * fwd.error_reset | REINITIALISED * fwd.reinitialised
        ints[FLAGS] = flags
        ints[FRAME] = -1 if step.frame is None else self._index(self._frames, step.frame)
        ints[PHI] = -1 if fwd is None else self._index(self._phis, fwd.phi)
        self._count += 1

    def numbers(self, rows: range, columns: slice | int) -> FloatArray:
        """The float64 ``columns`` of steps ``rows`` (a new array, (len(rows), ...))."""
        return _gather(self._numbers, rows, columns)

    def ints(self, rows: range, column: int) -> IntArray:
        """The int32 ``column`` (FLAGS, FRAME or PHI) of steps ``rows`` (len(rows),)."""
        return _gather(self._ints, rows, column)

    def flag(self, rows: range, bit: int) -> NDArray[np.bool_]:
        """One flag (ACCEPTED, RESTART, ...) of steps ``rows`` (len(rows),)."""
        return np.asarray((self.ints(rows, FLAGS) & bit) != 0, dtype=np.bool_)

    def frame_of(self, index: int) -> LocalFrame | None:
        """The frame of a FRAME column value."""
        return None if index < 0 else self._frames[index]

    def phi_blocks(self, rows: range, offset: int, n: int) -> FloatArray:
        """Phi's (n, n) block at ``offset`` for steps ``rows`` (len(rows), n, n)."""
        distinct = np.array([p[offset : offset + n, offset : offset + n] for p in self._phis])
        return np.asarray(distinct[self.ints(rows, PHI)], dtype=np.float64)

    def _index(self, distinct: list[_T], value: _T) -> int:
        """The index of ``value`` (by identity: it is held, so its id is its own) in
        ``distinct``, appended when new."""
        i = self._known.get(id(value))
        if i is None:
            i = self._known[id(value)] = len(distinct)
            distinct.append(value)
        return i

    @overload
    def __getitem__(self, k: int) -> FilterStep: ...
    @overload
    def __getitem__(self, k: slice) -> list[FilterStep]: ...
    def __getitem__(self, k: int | slice) -> FilterStep | list[FilterStep]:
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(self._count))]
        if k < 0:
            k += self._count
        if not 0 <= k < self._count:
            raise IndexError(k)
        numbers = self._numbers[k // CHUNK_STEPS][k % CHUNK_STEPS]
        flags, frame, phi = (int(v) for v in self._ints[k // CHUNK_STEPS][k % CHUNK_STEPS])
        forward = None
        if self.sizes is not None:
            forward = TrackerForward(
                self._phis[phi], numbers[PACKED:].copy(), self.sizes,
                bool(flags & ERROR_RESET), bool(flags & REINITIALISED),
            )  # fmt: skip
        return FilterStep(
            float(numbers[DT]), numbers[Z].copy(), numbers[R].copy(), bool(flags & ACCEPTED),
            bool(flags & RESTART), self.frame_of(frame), forward,
        )  # fmt: skip


def _gather(blocks: Sequence[NDArray[_D]], rows: range, columns: slice | int) -> NDArray[_D]:
    """Rows ``rows`` (step 1) of the row-blocked ``blocks``, ``columns`` only, as one array."""
    parts = []
    k = rows.start
    while k < rows.stop:
        b, r = divmod(k, CHUNK_STEPS)
        take = min(CHUNK_STEPS - r, rows.stop - k)
        parts.append(blocks[b][r : r + take, columns])
        k += take
    if not parts:
        raise IndexError(f"no steps in {rows}")
    return np.concatenate(parts)
