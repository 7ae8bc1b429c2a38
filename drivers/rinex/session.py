"""A RINEX observation file and its navigation file as a session of computed fixes.

RINEX has no position records: every position is computed, by
:class:`~markovgps.drivers.positioning.Positioner` (single-point positioning, RAIM, Doppler
velocity), from the observation epochs and the navigation file's ephemerides and ION/UTC.

* :func:`open_rinex_session` is the one entry point, for the commands (``OBS --nav NAV``)
  and for the device URI ``replay:OBS?nav=NAV``; without a navigation file it looks for
  one beside the observation file (:func:`find_nav_file`).
* :class:`RinexSession` streams the fixes (:meth:`RinexSession.fixes`); the ephemerides go
  to the positioner in t_oe order as the epochs reach them, so a 24 h navigation file
  never overflows its store (which keeps a few per satellite).
* :class:`RinexSource` is the session as an :class:`~..sources.base.EpochSource` for the
  daemon and ``markovgps replay`` (paced by the epochs' time tags divided by ``speed``;
  ``loop`` passes).

Navigation file beside ``OBS`` (first found wins; each also with ``.gz``): RINEX 2 short
names ``ssssdddf.yyo`` -> ``.yyn``, ``.yyp`` (mixed); ``NAME.obs`` -> ``NAME.nav``,
``NAME.rnx``; RINEX 3 long names ``..._MO.rnx`` / ``..._GO.rnx`` -> the same station and start
with ``_GN.rnx``, then ``_MN.rnx``; finally the only navigation file of the directory (by
those endings), when there is exactly one.
"""

from __future__ import annotations

import collections
import logging
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from markovgps.core.errors import DeviceError, EndOfSourceError, PositioningError
from markovgps.core.gnss.ephemeris import EXTENDED_FIT_HALF_INTERVAL_S, toe_gps_s
from markovgps.core.gnss.spp import SppOptions
from markovgps.core.gnss.types import ObservationEpoch

from ..epoch import Epoch
from ..gpstime import SECONDS_PER_WEEK
from ..positioning import ComputedFix, Positioner
from ..sources.base import Clock, EpochSource, MonotonicClock, due_now
from ..sources.uri import ReplaySettings
from .nav import NavData, read_nav
from .obs import ObsReader

log = logging.getLogger(__name__)

PROTOCOL = "rinex-spp"
_SHORT_NAME = re.compile(r"^(.{4}\d{3}.)\.(\d\d)[oO]$")  # ssssdddf.yyo
_LONG_NAME = re.compile(r"^(.{9}_[A-Z]_\d{11}_\d\d[A-Z])_.*_[A-Z]O\.(rnx|RNX)$")
_NAV_NAME = re.compile(r"(\.\d\d[nNpP]|\.nav|\.NAV|_[GM]N\.(rnx|RNX))$")


def _strip_gz(name: str) -> str:
    return name[:-3] if name.lower().endswith(".gz") else name


def _nav_candidates(obs: Path) -> list[Path]:
    """Conventional navigation file names for ``obs``, in order of preference."""
    name = _strip_gz(obs.name)
    stems: list[str] = []
    short = _SHORT_NAME.match(name)
    long = _LONG_NAME.match(name)
    if short:
        upper = name[-1] == "O"
        stems += [f"{short[1]}.{short[2]}{c.upper() if upper else c}" for c in "np"]
    elif long:
        stems += [f"{long[1]}_GN.{long[2]}", f"{long[1]}_MN.{long[2]}"]
    else:
        base = name.rsplit(".", 1)[0] if "." in name else name
        stems += [f"{base}.nav", f"{base}.NAV", f"{base}.rnx"]
    return [obs.with_name(s + gz) for s in stems for gz in ("", ".gz")]


def find_nav_file(obs_path: str | Path) -> Path | None:
    """The navigation file beside ``obs_path`` (see the module docstring), or None."""
    obs = Path(obs_path)
    for candidate in _nav_candidates(obs):
        if candidate != obs and candidate.is_file():
            return candidate
    try:
        beside = sorted(
            p for p in obs.parent.iterdir() if p.is_file() and _NAV_NAME.search(_strip_gz(p.name))
        )
    except OSError:
        return None
    if len(beside) == 1:
        log.info("%s: using %s, the only navigation file beside it", obs, beside[0].name)
        return beside[0]
    return None


@dataclass(frozen=True, slots=True)
class SessionCounts:
    """Epochs read, fixes computed, epochs without a fix by reason (the positioner's)."""

    epochs: int
    fixes: int
    unsolved: dict[str, int]


class RinexSession:
    """An observation file being read, its navigation data and the positioner."""

    def __init__(
        self,
        obs_path: Path,
        nav_path: Path,
        nav: NavData,
        device: str,
        options: SppOptions | None = None,
    ) -> None:
        self.obs_path = obs_path
        self.nav_path = nav_path
        self.nav = nav
        self.reader = ObsReader(obs_path)
        self.positioner = Positioner(device, protocol=PROTOCOL, options=options)
        if nav.ion_utc is not None:
            self.positioner.set_ion_utc(nav.ion_utc)
        self._pending = sorted(nav.ephemerides, key=toe_gps_s, reverse=True)
        self._unsolved: collections.Counter[str] = collections.Counter()
        self._epochs = 0
        self._fixes = 0

    @property
    def counts(self) -> SessionCounts:
        return SessionCounts(self._epochs, self._fixes, dict(self._unsolved))

    def fixes(self) -> Iterator[ComputedFix]:
        """A computed fix for every epoch that solves; the others are counted by reason."""
        for obs in self.reader.epochs():
            self._epochs += 1
            fix = self.solve(obs)
            if fix is not None:
                yield fix

    def solve(self, obs: ObservationEpoch) -> ComputedFix | None:
        """One epoch's fix (ephemerides up to its time given to the positioner first)."""
        if obs.gps_week is None:  # not from a RINEX file, whose epochs all have their week
            self._unsolved["no_week"] += 1
            return None
        t_gps_s = obs.gps_week * SECONDS_PER_WEEK + obs.receive_tow_s
        horizon_s = t_gps_s + EXTENDED_FIT_HALF_INTERVAL_S
        pending = self._pending
        while pending and toe_gps_s(pending[-1]) <= horizon_s:
            self.positioner.add_ephemeris(pending.pop())
        if not len(self.positioner.ephemerides):
            self._unsolved["no_ephemeris"] += 1
            return None
        try:
            fix = self.positioner.position(obs)
        except PositioningError as exc:
            reason = "raim_failed" if "residual test" in str(exc) else "unsolved"
            self._unsolved[reason] += 1
            log.debug("%s: no position at %d/%.1f: %s", self.obs_path, obs.gps_week,
                      obs.receive_tow_s, exc)  # fmt: skip
            return None
        self._fixes += 1
        return fix

    def close(self) -> None:
        self.reader.close()


def open_rinex_session(
    obs_path: str | Path,
    nav_path: str | Path | None = None,
    *,
    device: str | None = None,
    options: SppOptions | None = None,
) -> RinexSession:
    """Open a RINEX observation file with its navigation file (found beside it when
    ``nav_path`` is None) for computed fixes.

    Raises DeviceError when a file cannot be read or no navigation file is found,
    ProtocolError when a file is not RINEX (or is Hatanaka-compressed).
    """
    obs = Path(obs_path)
    if not obs.is_file():
        raise DeviceError(f"{obs}: no such RINEX observation file")
    if nav_path is None:
        found = find_nav_file(obs)
        if found is None:
            tried = ", ".join(p.name for p in _nav_candidates(obs) if not p.name.endswith(".gz"))
            raise DeviceError(
                f"{obs}: no navigation file given and none found beside it (looked for "
                f"{tried} or a single *.nav/*.yyn/*_GN.rnx/*_MN.rnx); give one (--nav or ?nav=)"
            )
        nav_file = found
    else:
        nav_file = Path(nav_path)
    nav = read_nav(nav_file)
    if not nav.ephemerides:
        raise DeviceError(f"{nav_file}: no GPS ephemeris in the navigation file")
    others = ", ".join(f"{k} {v}" for k, v in sorted(nav.skipped.items()))
    log.info("%s: %d GPS ephemerides%s", nav_file, len(nav.ephemerides),
             f" (skipped: {others})" if others else "")  # fmt: skip
    return RinexSession(obs, nav_file, nav, device or str(obs), options)


class RinexSource(EpochSource):
    """``replay:OBS[?nav=NAV]`` of a RINEX observation file: computed fixes as epochs.

    Paced by the epochs' time tags divided by ``speed`` (``inf``: not at all); ``loop``
    plays the file that many times (the time tags start over, as a receiver's would after
    a reset). ``rate`` and ``chunk`` do not apply.
    """

    def __init__(
        self, settings: ReplaySettings, clock: Clock | None = None, name: str | None = None
    ) -> None:
        self._settings = settings
        self._clock = clock or MonotonicClock()
        self._name = name or settings.path
        self._session: RinexSession | None = None
        self._fixes: Iterator[ComputedFix] | None = None
        self._pending: tuple[Epoch, float] | None = None
        self._first_s: float | None = None
        self._start_mono_s = 0.0
        self.passes = 0
        self.session_counts: list[SessionCounts] = []

    @property
    def path(self) -> str:
        return self._name

    @property
    def live(self) -> bool:
        return False

    def open(self) -> None:
        self.passes = 0
        self._clock.reset()
        self._start_pass()

    def _start_pass(self) -> None:
        self._session = open_rinex_session(
            self._settings.path, self._settings.nav_path, device=self._name
        )
        self._fixes = self._session.fixes()
        self._first_s = None
        self._start_mono_s = self._clock.now_s()
        log.info("replaying RINEX %s with %s at speed %g", self._settings.path,
                 self._session.nav_path, self._settings.speed)  # fmt: skip

    def close(self) -> None:
        self._clock.interrupt()
        if self._session is not None:
            self.session_counts.append(self._session.counts)
            self._session.close()
            self._session = None
        self._fixes = None

    def read(self, timeout_s: float) -> Epoch | None:
        if self._pending is None:
            self._pending = self._next()
        epoch, due_s = self._pending
        if not due_now(self._clock, due_s, timeout_s):
            return None
        self._pending = None
        return epoch

    def _next(self) -> tuple[Epoch, float]:
        while True:
            if self._fixes is None:
                raise EndOfSourceError(f"{self._name}: closed")
            fix = next(self._fixes, None)
            if fix is not None:
                break
            self.passes += 1
            loop = self._settings.loop
            self.close()
            if loop is not None and self.passes >= loop:
                raise EndOfSourceError(f"{self._name}: end of replay after {self.passes} pass(es)")
            self._clock.reset()
            self._start_pass()
        epoch = fix.epoch
        time_s = epoch.time_s if epoch.time_s is not None else 0.0
        if self._first_s is None:
            self._first_s = time_s
        speed = self._settings.speed
        offset_s = 0.0 if math.isinf(speed) else (time_s - self._first_s) / speed
        return epoch, self._start_mono_s + offset_s
