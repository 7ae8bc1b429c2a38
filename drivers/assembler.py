"""NMEA epoch assembly: one :class:`~.epoch.Epoch` per receiver time tag.

A receiver sends a fix as a burst of sentences ("a cycle"): some carry the UTC time of day
(GGA, RMC, GLL, GNS, GST, ZDA, Trimble GGK/PJK), some carry none (GSA, GSV, VTG). The
order differs from receiver to receiver, sentences go missing, ZDA may already carry the
next second, and only RMC/ZDA/GGK carry the date. :class:`NmeaAssembler` groups records
by time tag and emits each epoch as soon as its cycle is complete:

* **Time tags.** A time-tagged record joins the pending epoch of its tag (tags within
  10 ms are one tag, as in gpsd). A record without a time joins the epoch of the most
  recent tag while that epoch is still open; after that epoch has been emitted it is kept
  for the next epoch (so "GSA before GGA" orders work too).
* **Cycle learning** (as gpsd does): when a tag newer than every tag seen so far arrives, a
  new cycle starts; the sentence seen just before it (any type, a GSV only when it is the
  last part of its group) is learned as the *cycle ender*. From then on the epoch is
  emitted the moment the ender arrives. A cycle that lacks the ender is emitted when the
  next cycle starts, or by :meth:`NmeaAssembler.flush` (end of stream or timeout).
  Untimed sentences are attributed to the most recent time tag (receivers send GSA/GSV
  after the position); for a receiver that starts its burst with them ("GSA RMC GGA") the
  learned ender is that GSA, so each epoch is complete only when the next burst begins:
  a live source should call ``flush()`` when the line goes quiet.
* **Dates.** An epoch's date comes from its own RMC/ZDA/GGK, else from the last date seen
  (advanced across midnight); two-digit years take the century of the date hint (a log's
  ``# Date:`` header) or 2000, as gpsd. An epoch before any date has ``time_s = None``.
* **Fix mode** follows gpsd's reading of each sentence, in arrival order: GGA gives 2D
  with a position, 3D with an altitude and at least 4 satellites, no fix with fewer than 3
  satellites; RMC/GLL give 2D (never lowering a 3D seen in the same cycle) and no fix when
  invalid; GNS like GGA; GSA's fix dimension overrides; GGK gives 3D with a height.
* **Status** comes from the GGA/GGK quality when present (it tells RTK fixed from float),
  else from the FAA mode indicator of RMC/GNS/GLL.
* GST fills :class:`~.epoch.ReceiverSigmas`, GSA fills :class:`~.epoch.Dops`, and the
  GSV groups completed during a cycle give a :class:`~.sky.Sky` emitted after its epoch.

Heights are reported as sent: GGA/GNS give ``alt_msl_m`` and ``geoid_sep_m``, GGK
``alt_hae_m``; nothing is derived (no geoid model, no HAE = MSL + separation).
"""

from __future__ import annotations

import calendar
import logging
from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import date

from .epoch import Discards, Dops, Epoch, FixMode, FixStatus, ReceiverSigmas
from .nmea import (
    NmeaAltitude,
    NmeaGrid,
    NmeaGsa,
    NmeaGst,
    NmeaGsv,
    NmeaPosition,
    NmeaRecord,
    NmeaVtg,
    NmeaZda,
)
from .sky import Satellite, Sky

log = logging.getLogger(__name__)

DAY_MS = 86_400_000
SAME_TAG_MS = 5  # tags this close are one tag (one receiver cycle)
JUMP_BACK_MS = 3_000  # a tag this much older than the newest starts a new cycle
MAX_PENDING = 4  # open epochs kept at most; the oldest is emitted when exceeded
MAX_CYCLE_KEYS = 200
_TWO_DIGIT_YEAR = 100


@dataclass(slots=True)
class _Pending:
    """The records of one time tag collected so far."""

    tag_ms: int
    records: list[NmeaRecord] = field(default_factory=list)
    date: tuple[int, int, int] | None = None
    has_fix: bool = False
    gsv_done: list[tuple[str, tuple[Satellite, ...]]] = field(default_factory=list)


class NmeaAssembler:
    """Turns decoded NMEA records of one device into epochs (and SKY reports)."""

    def __init__(self, device: str, date_hint: date | None = None) -> None:
        self.device = device
        self.century = (date_hint.year // 100) * 100 if date_hint is not None else 2000
        self._pending: dict[int, _Pending] = {}
        self._floating: list[NmeaRecord] = []  # untagged records waiting for the next tag
        self._current: int | None = None  # tag of the most recent time-tagged record
        self._newest: int | None = None
        self._emitted: list[int] = []  # recently emitted tags (most recent last)
        self._cycle_keys: list[str] = []  # sentence keys of the current cycle, in order
        self._last_mode = FixMode.UNKNOWN  # mode of the last epoch emitted
        self.ender: str | None = None  # learned key of the cycle-ending sentence
        self._last_date: tuple[int, int, int] | None = None  # full (y, m, d)
        self._last_date_tag: int = 0
        self._gsv_parts: dict[str, list[NmeaGsv]] = {}
        self.late_records = 0  # time-tagged records for an epoch already emitted
        self.discards = Discards()

    # -- input -----------------------------------------------------------------------------

    def set_date_hint(self, date_hint: date) -> None:
        """Take the century for two-digit years from ``date_hint`` (a ``# Date:`` line)."""
        self.century = (date_hint.year // 100) * 100

    def add(self, record: NmeaRecord | None, key: str) -> list[Epoch | Sky]:
        """Take one sentence (``record`` ``None`` for a sentence type not decoded).

        ``key`` identifies the sentence type for cycle learning (see :func:`cycle_key`).
        Returns the epochs (and skies) completed by it.
        """
        out: list[Epoch | Sky] = []
        tag = _tag_of(record)
        if tag is not None and record is not None:
            pending = self._find(tag)
            if pending is None and self._was_emitted(tag):
                self.late_records += 1
                self._note_date(record)
                self._note_key(record, key)
                return out
            if pending is None and self._starts_cycle(tag):
                self._learn_ender()
                self._close_before_cycle(tag, out)
                self._newest = tag
            if pending is None:
                pending = self._open(tag, out)
            self._merge(pending, record)
            self._current = pending.tag_ms
        elif record is not None:
            target = self._find(self._current) if self._current is not None else None
            if target is not None:
                self._merge(target, record)
            else:
                self._floating.append(record)
        if not self._note_key(record, key):
            return out
        if key == self.ender and self._current is not None:
            self._close(self._current, out)
        return out

    def flush(self) -> list[Epoch | Sky]:
        """Emit every pending epoch (end of stream, or the receiver went quiet)."""
        out: list[Epoch | Sky] = []
        for tag in sorted(self._pending):
            self._close(tag, out)
        return out

    # -- bookkeeping -----------------------------------------------------------------------

    def _starts_cycle(self, tag: int) -> bool:
        """A tag not pending starts a cycle when it is newer than all seen, or older
        (the receiver's clock went back)."""
        newest = self._newest
        return newest is None or tag > newest + SAME_TAG_MS or tag < newest - JUMP_BACK_MS

    def _note_key(self, record: NmeaRecord | None, key: str) -> bool:
        """Record ``key`` in this cycle's sequence; False for a GSV part that is not last."""
        if isinstance(record, NmeaGsv) and record.msg_num < record.msg_count:
            return False
        keys = self._cycle_keys
        if len(keys) < MAX_CYCLE_KEYS:
            keys.append(key)
        return True

    def _learn_ender(self) -> None:
        """At a cycle start: the last sentence type that occurred once in the ended cycle."""
        keys = self._cycle_keys
        for key in reversed(keys):
            if keys.count(key) == 1:
                if key != self.ender:
                    log.debug("%s: cycle ender is now %s", self.device, key)
                self.ender = key
                break
        keys.clear()

    def _note_date(self, record: NmeaRecord | None) -> None:
        record_date = getattr(record, "date", None)
        tod_ms = getattr(record, "tod_ms", None)
        if record_date is not None and tod_ms is not None:
            self._last_date = self._full_date(record_date)
            self._last_date_tag = tod_ms

    def _find(self, tag: int | None) -> _Pending | None:
        if tag is None:
            return None
        pending = self._pending.get(tag)
        if pending is not None:
            return pending
        for other, candidate in self._pending.items():
            if abs(other - tag) <= SAME_TAG_MS:
                return candidate
        return None

    def _was_emitted(self, tag: int) -> bool:
        return any(abs(tag - other) <= SAME_TAG_MS for other in self._emitted)

    def _open(self, tag: int, out: list[Epoch | Sky]) -> _Pending:
        if len(self._pending) >= MAX_PENDING:
            self._close(min(self._pending), out)
        pending = _Pending(tag)
        self._pending[tag] = pending
        if self._floating:
            floating, self._floating = self._floating, []
            for record in floating:
                self._merge(pending, record)
        return pending

    def _merge(self, pending: _Pending, record: NmeaRecord) -> None:
        if isinstance(record, NmeaGsv):
            done = self._gsv_part(record)
            if done is not None:
                pending.gsv_done.append((record.talker, done))
            return
        pending.records.append(record)
        if isinstance(record, NmeaPosition | NmeaGrid):
            pending.has_fix = True
        record_date = getattr(record, "date", None)
        if record_date is not None:
            pending.date = self._full_date(record_date)
            self._last_date = pending.date
            self._last_date_tag = pending.tag_ms

    def _gsv_part(self, part: NmeaGsv) -> tuple[Satellite, ...] | None:
        """Collect GSV parts per talker; the satellites once the group is complete."""
        group_key = f"{part.talker}:{part.signal_id}"
        parts = self._gsv_parts.setdefault(group_key, [])
        if part.msg_num == 1:
            parts.clear()
        if part.msg_num != len(parts) + 1:
            parts.clear()  # a part went missing: drop the group
            return None
        parts.append(part)
        if part.msg_num < part.msg_count:
            return None
        satellites = tuple(
            Satellite(part.talker, view.prn, view.elevation_deg, view.azimuth_deg, view.snr_dbhz)
            for p in parts
            for view in p.satellites
        )
        parts.clear()
        return satellites

    def _full_date(self, sent: tuple[int, int, int]) -> tuple[int, int, int]:
        year, month, day = sent
        if year < _TWO_DIGIT_YEAR:
            year += self.century
            if year >= 2080:  # as gpsd: two-digit years wrap at 2080
                year -= 100
        return (year, month, day)

    def _close_before_cycle(self, tag: int, out: list[Epoch | Sky]) -> None:
        """A cycle starts with ``tag``: emit the current epoch and any older one.

        Pending epochs newer than the current one stay open (a ZDA that already carries
        the next second); after the clock went back (or past midnight) all are emitted.
        """
        jumped = self._newest is not None and tag < self._newest - JUMP_BACK_MS
        current = self._current
        for pending_tag in sorted(self._pending):
            if jumped or (current is not None and pending_tag <= current + SAME_TAG_MS):
                self._close(pending_tag, out)

    def _close(self, tag: int, out: list[Epoch | Sky]) -> None:
        pending = self._pending.pop(tag, None)
        if pending is None:
            return
        self._emitted.append(tag)
        if len(self._emitted) > 2 * MAX_PENDING:
            del self._emitted[0]
        if not pending.has_fix:
            return  # only ZDA/GST/GSA for this tag: nothing to report
        epoch, sky = self._build(pending)
        out.append(epoch)
        if sky is not None:
            out.append(sky)

    # -- building ---------------------------------------------------------------------------

    def _time_s(self, pending: _Pending, tod_ms: int) -> float | None:
        ymd = pending.date
        day_shift = 0
        if ymd is None:
            ymd = self._last_date
            if ymd is None:
                return None
            if tod_ms < self._last_date_tag - DAY_MS // 2:
                day_shift = 1
            elif tod_ms > self._last_date_tag + DAY_MS // 2:
                day_shift = -1
        try:
            midnight = calendar.timegm((ymd[0], ymd[1], ymd[2], 0, 0, 0, 0, 0, 0))
        except (ValueError, OverflowError):
            return None
        return midnight + day_shift * 86_400 + tod_ms / 1000.0

    def _build(self, pending: _Pending) -> tuple[Epoch, Sky | None]:
        mode = FixMode.UNKNOWN
        quality_status: FixStatus | None = None
        faa_status: FixStatus | None = None
        lat = lon = alt_msl = alt_hae = geoid_sep = None
        speed = track = None
        sats_used: int | None = None
        gga_hdop: float | None = None
        gsa_by_talker: dict[str, NmeaGsa] = {}
        gst: NmeaGst | None = None
        vtg: NmeaVtg | None = None
        garmin: NmeaAltitude | None = None
        magvar: float | None = None
        tod_ms = pending.tag_ms
        has_altitude = False
        for record in pending.records:
            if isinstance(record, NmeaPosition):
                if record.tod_ms is not None:
                    tod_ms = record.tod_ms
                has_position = record.lat_deg is not None and record.lon_deg is not None
                kind = record.sentence
                if record.alt_msl_m is not None or record.alt_hae_m is not None:
                    has_altitude = True
                if kind in {"GGA", "GNS"}:
                    used = record.satellites_used if record.satellites_used is not None else 0
                    if kind == "GNS" and not record.valid:
                        mode = FixMode.NO_FIX
                    elif has_position:
                        if kind == "GGA" and used < 3:
                            # gpsd: too few satellites for a fix; a second GGA of the cycle
                            # (another constellation's count) does not undo a first one
                            if mode < FixMode.FIX_2D:
                                mode = FixMode.NO_FIX
                        elif record.alt_msl_m is not None and used >= 4:
                            mode = FixMode.FIX_3D
                        elif mode != FixMode.FIX_3D:
                            mode = FixMode.FIX_2D
                    else:
                        mode = FixMode.NO_FIX
                    if kind == "GGA":
                        quality_status = record.status
                    else:
                        faa_status = record.status
                    if record.satellites_used is not None:
                        sats_used = record.satellites_used
                    if record.hdop is not None:
                        gga_hdop = record.hdop
                elif kind == "GGK":
                    quality_status = record.status
                    if record.valid and has_position:
                        mode = FixMode.FIX_3D if record.alt_hae_m is not None else FixMode.FIX_2D
                    else:
                        mode = FixMode.NO_FIX
                    if record.satellites_used is not None:
                        sats_used = record.satellites_used
                else:  # RMC, GLL: no fix dimension; keep the 3D of this or the last epoch
                    faa_status = record.status
                    if record.valid and has_position:
                        holding_3d = has_altitude or self._last_mode == FixMode.FIX_3D
                        if mode != FixMode.FIX_3D:
                            mode = FixMode.FIX_3D if holding_3d else FixMode.FIX_2D
                    else:
                        mode = FixMode.NO_FIX
                if record.valid and has_position:
                    lat, lon = record.lat_deg, record.lon_deg
                if record.alt_msl_m is not None:
                    alt_msl = record.alt_msl_m
                if record.alt_hae_m is not None:
                    alt_hae = record.alt_hae_m
                if record.geoid_sep_m is not None:
                    geoid_sep = record.geoid_sep_m
                if record.speed_mps is not None:
                    speed = record.speed_mps
                if record.track_deg is not None:
                    track = record.track_deg
                if record.magvar_deg is not None:
                    magvar = record.magvar_deg
            elif isinstance(record, NmeaGsa):
                gsa_by_talker[f"{record.talker}:{record.system_id}"] = record
                if record.nav_mode in (1, 2, 3):
                    claim = FixMode(record.nav_mode)
                    holding_3d = FixMode.FIX_3D in (mode, self._last_mode)
                    if claim == FixMode.FIX_2D and has_altitude and holding_3d:
                        claim = FixMode.FIX_3D  # gpsd does not drop a 3D fix with altitude
                    mode = claim
            elif isinstance(record, NmeaGst):
                gst = record
            elif isinstance(record, NmeaVtg):
                vtg = record
            elif isinstance(record, NmeaAltitude):
                garmin = record
            elif isinstance(record, NmeaGrid) and quality_status is None:
                quality_status = record.status
        if vtg is not None and vtg.valid:
            if speed is None:
                speed = vtg.speed_mps
            if track is None:
                track = vtg.track_deg
        if garmin is not None and garmin.alt_msl_m is not None and alt_msl is None:
            # Garmin's altitude (whole feet) where no sentence of the cycle gave a better one;
            # gpsd takes its mode as well, which lifts a 2-D RMC/GLL fix to 3-D
            alt_msl = garmin.alt_msl_m
            if garmin.nav_mode == FixMode.FIX_3D and mode == FixMode.FIX_2D:
                mode = FixMode.FIX_3D
        status = quality_status if quality_status is not None else faa_status
        if mode < FixMode.FIX_2D:
            status = FixStatus.UNKNOWN
            lat = lon = alt_msl = alt_hae = speed = track = magvar = None
        elif mode == FixMode.FIX_2D:
            alt_msl = alt_hae = None
        used_by_gnss = _used_by_gnss(gsa_by_talker.values())
        if sats_used is None and gsa_by_talker:
            sats_used = sum(len(prns) for prns in used_by_gnss.values())
        dops = _dops(gsa_by_talker, gga_hdop)
        sigmas = None
        if gst is not None:
            sigmas = ReceiverSigmas(
                gst.rms_m,
                gst.major_m,
                gst.minor_m,
                gst.orient_deg,
                gst.lat_m,
                gst.lon_m,
                gst.alt_m,
            )
        self._last_mode = mode
        time_s = self._time_s(pending, tod_ms)
        epoch = Epoch(
            device=self.device,
            time_s=time_s,
            mode=mode,
            status=status if status is not None else FixStatus.UNKNOWN,
            lat_deg=lat,
            lon_deg=lon,
            alt_hae_m=alt_hae,
            alt_msl_m=alt_msl,
            geoid_sep_m=geoid_sep,
            speed_mps=speed,
            track_deg=track,
            magvar_deg=magvar,
            satellites_used=sats_used,
            dops=dops,
            sigmas=sigmas,
            discards=self.discards,
            protocol="nmea",
        )
        sky = None
        if pending.gsv_done:
            every = set().union(*used_by_gnss.values())
            satellites = tuple(
                Satellite(
                    s.gnss,
                    s.prn,
                    s.elevation_deg,
                    s.azimuth_deg,
                    s.snr_dbhz,
                    s.prn in used_by_gnss.get(_TALKER_GNSS.get(s.gnss, ANY_GNSS), every)
                    or s.prn in used_by_gnss.get(ANY_GNSS, ()),
                )
                for _, group in pending.gsv_done
                for s in group
            )
            if all(s.azimuth_deg == 0.0 for s in satellites):
                # gpsd: every azimuth 0 is a receiver's "no data" (SiRF, Skytraq), not a view
                satellites = ()
            sky = Sky(self.device, time_s, satellites, dops, sats_used, "nmea")
        return epoch, sky


# Constellation of an NMEA talker and of a GSA system ID (NMEA 4.10).
_TALKER_GNSS = {
    "GP": "GPS",
    "GL": "GLONASS",
    "GA": "Galileo",
    "GB": "BeiDou",
    "BD": "BeiDou",
    "GQ": "QZSS",
    "QZ": "QZSS",
    "GI": "NavIC",
}
_SYSTEM_GNSS = {1: "GPS", 2: "GLONASS", 3: "Galileo", 4: "BeiDou", 5: "QZSS", 6: "NavIC"}
ANY_GNSS = "any"  # a GN GSA without system ID: PRNs of any constellation


def _used_by_gnss(gsas: Iterable[NmeaGsa]) -> dict[str, set[int]]:
    """Satellites used in the fix, per constellation (GSA talker or system ID)."""
    used: dict[str, set[int]] = {}
    for gsa in gsas:
        gnss = _SYSTEM_GNSS.get(gsa.system_id or 0) or _TALKER_GNSS.get(gsa.talker, ANY_GNSS)
        used.setdefault(gnss, set()).update(gsa.prns)
    return used


def _dops(gsa_by_talker: dict[str, NmeaGsa], gga_hdop: float | None) -> Dops | None:
    pdop = hdop = vdop = None
    for gsa in gsa_by_talker.values():
        pdop = gsa.pdop if gsa.pdop is not None else pdop
        hdop = gsa.hdop if gsa.hdop is not None else hdop
        vdop = gsa.vdop if gsa.vdop is not None else vdop
    if hdop is None:
        hdop = gga_hdop
    if pdop is None and hdop is None and vdop is None:
        return None
    return Dops(hdop=hdop, vdop=vdop, pdop=pdop)


def _tag_of(record: NmeaRecord | None) -> int | None:
    if isinstance(record, NmeaPosition | NmeaGst | NmeaZda | NmeaGrid):
        return record.tod_ms
    return None


def cycle_key(address: str) -> str:
    """The sentence-type key used for cycle learning.

    The talker is dropped (receivers mix GP and GN for the same sentence) except for GSA
    and GSV, which come once per constellation.
    """
    if address[:1] == "P" or len(address) != 5:
        return address
    kind = address[2:]
    if kind in {"GSA", "GSV"}:
        return address
    return kind
