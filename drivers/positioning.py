"""Positions computed from a receiver's raw measurements (single-point positioning).

A Trimble Data Collector stream of a 4000-class receiver carries RT17 measurements
(0x57 record 17) and ephemerides/ION (0x55), and no position. :class:`Positioner`
keeps the stream's ephemerides (:class:`~markovgps.core.gnss.ephemeris.EphemerisStore`)
and ION/UTC, turns each measurement epoch into an
:class:`~markovgps.core.gnss.types.ObservationEpoch`, has
:func:`markovgps.core.gnss.spp.solve` compute the fix and returns it as an
:class:`~markovgps.drivers.epoch.Epoch` (mode 3-D, status autonomous, the DOPs, the
solution's covariance in ``position_cov_enu_m2`` and its 1-sigma figures in ``sigmas``,
the Doppler velocity in ``vel_enu_mps``) and a :class:`~markovgps.drivers.sky.Sky` of
the satellites used (the one excluded by RAIM listed as not used).

Other sources of observations (RINEX) call :meth:`Positioner.position` with their
:class:`ObservationEpoch` directly.

The GPS week of a record 17 (which carries only a time of week): the week that puts it
nearest the latest ephemeris' t_oe; else nearest the date hint (noon UTC of that day);
else the configured week. Without any of these the epoch is an error that says so.
GPS-UTC comes from the ION/UTC record's ``delta_t_ls``, else from the table in
:mod:`~markovgps.drivers.gpstime`.

Nothing here raises on bad input: an epoch that cannot be solved is counted by reason in
:attr:`Positioner.counters` and skipped (logged at debug level; the first missing-week
error is logged as a warning, since only the user can fix that). Measurement epochs
before the stream's first ephemeris are counted as ``no_ephemeris``.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass
from datetime import UTC, date, datetime

from markovgps.core.errors import IntegrityError, PositioningError
from markovgps.core.gnss.constants import SECONDS_PER_WEEK
from markovgps.core.gnss.ephemeris import EphemerisStore
from markovgps.core.gnss.spp import SppOptions, SppSolution, solve
from markovgps.core.gnss.types import (
    GpsEphemeris,
    IonUtc,
    ObservationEpoch,
    SatelliteObservation,
)

from .epoch import Dops, Epoch, FixMode, FixStatus, ReceiverSigmas
from .gpstime import GPS_EPOCH_UNIX_S, gps_to_unix_s, leap_seconds_at_gps
from .sky import Satellite, Sky
from .trimble_records import RawMeasurementEpoch

logger = logging.getLogger(__name__)

#: What a measurement epoch without a GPS week is told: the three sources of the week.
WEEK_UNKNOWN = (
    "the GPS week of the measurements is unknown: no ephemeris has arrived yet, and there is "
    "no date hint or configured week; give the recording's date (--date YYYY-MM-DD, or a "
    "'# Date:' header in the recording) or the GPS week ([device] gps_week in the "
    "configuration, or --gps-week N)"
)


@dataclass(frozen=True, slots=True)
class ComputedFix:
    """One computed fix: the epoch for the filter, the sky for clients, the core solution."""

    epoch: Epoch
    sky: Sky
    solution: SppSolution


class Positioner:
    """Single-point positions for one receiver's measurement epochs."""

    def __init__(
        self,
        device: str,
        *,
        protocol: str = "spp",
        date_hint: date | None = None,
        gps_week: int | None = None,
        options: SppOptions | None = None,
    ) -> None:
        self.device = device
        self.protocol = protocol
        self.date_hint = date_hint
        self.configured_week = gps_week
        self.options = options if options is not None else SppOptions()
        self.ephemerides = EphemerisStore()
        self.ion: IonUtc | None = None
        self.counters: Counter[str] = Counter()
        self._last_ecef_m: tuple[float, float, float] | None = None
        self._warned_week = False

    # -- inputs ---------------------------------------------------------------

    def add_ephemeris(self, eph: GpsEphemeris) -> None:
        """Keep a broadcast ephemeris (the latest per PRN and IODE)."""
        self.ephemerides.add(eph)

    def set_ion_utc(self, ion: IonUtc) -> None:
        """Use these Klobuchar and GPS-UTC parameters from now on."""
        self.ion = ion

    def feed(self, report: object) -> ComputedFix | None:
        """Take one decoded DCOL report: ephemerides and ION are kept, a measurement epoch
        is solved (``None`` when it cannot be; the reason is counted)."""
        if isinstance(report, GpsEphemeris):
            self.add_ephemeris(report)
        elif isinstance(report, IonUtc):
            self.set_ion_utc(report)
        elif isinstance(report, RawMeasurementEpoch):
            if not len(self.ephemerides):
                self.counters["no_ephemeris"] += 1
                return None
            observations = self.observation_epoch(report)
            if observations.gps_week is None:
                self._count_failure("no_week", WEEK_UNKNOWN)
                return None
            try:
                return self.position(observations)
            except IntegrityError as exc:
                self._count_failure("raim_failed", str(exc))
            except PositioningError as exc:
                self._count_failure("unsolved", str(exc))
        return None

    # -- conversion -----------------------------------------------------------

    def observation_epoch(self, raw: RawMeasurementEpoch) -> ObservationEpoch:
        """The record 17 as core's observations, with its GPS week resolved (module doc).

        L1 ranges tracked with P code become ``p1_m``, with C/A ``c1_m``; an L2 range
        (never the codeless squared L2, which has none) becomes ``p2_m``. RT17's Doppler
        already has the RINEX sign (RTKLIB's ``rt17.c`` copies it unchanged).
        """
        sats = tuple(
            SatelliteObservation(
                prn=m.prn,
                c1_m=None if m.l1_p_code else m.l1_pseudorange_m,
                p1_m=m.l1_pseudorange_m if m.l1_p_code else None,
                p2_m=None if m.l2_squared else m.l2_pseudorange_m,
                d1_hz=m.l1_doppler_hz,
                snr1_dbhz=m.l1_snr_db,
            )
            for m in raw.measurements
        )
        return ObservationEpoch(self._week_of(raw.receive_tow_s), raw.receive_tow_s, sats)

    def _week_of(self, tow_s: float) -> int | None:
        reference_s = self.ephemerides.latest_toe_gps_s
        if reference_s is None and self.date_hint is not None:
            noon = datetime(
                self.date_hint.year, self.date_hint.month, self.date_hint.day, 12, tzinfo=UTC
            )
            gps_s = noon.timestamp() - GPS_EPOCH_UNIX_S
            reference_s = gps_s + leap_seconds_at_gps(gps_s)
        if reference_s is None and self.configured_week is not None:
            return self.configured_week
        if reference_s is None:
            return None
        week = round((reference_s - tow_s) / SECONDS_PER_WEEK)
        return week if week >= 0 else None

    # -- solving --------------------------------------------------------------

    def position(self, observations: ObservationEpoch) -> ComputedFix:
        """Solve one epoch of observations; raises PositioningError when it cannot be."""
        if observations.gps_week is None:
            raise PositioningError(WEEK_UNKNOWN)
        solution = solve(observations, self.ephemerides, self.ion, self.options, self._last_ecef_m)
        self._last_ecef_m = solution.position_ecef_m
        self.counters["solved"] += 1
        if solution.excluded_prns:
            self.counters["raim_exclusions"] += 1
        time_s = self._utc_s(solution.gps_time_s)
        return ComputedFix(self._epoch(solution, time_s), self._sky(solution, time_s), solution)

    def _utc_s(self, gps_s: float) -> float:
        week, tow_s = divmod(gps_s, SECONDS_PER_WEEK)
        leap: int | None = None
        ion = self.ion
        if ion is not None and math.isfinite(ion.delta_t_ls_s) and 0 <= ion.delta_t_ls_s < 100:
            leap = round(ion.delta_t_ls_s)
        return gps_to_unix_s(int(week), tow_s, leap)

    def _epoch(self, sol: SppSolution, time_s: float) -> Epoch:
        cov = sol.position_cov_enu_m2
        residuals = [s.residual_m for s in sol.satellites]
        return Epoch(
            device=self.device,
            time_s=time_s,
            mode=FixMode.FIX_3D,
            status=FixStatus.AUTONOMOUS,
            lat_deg=sol.lat_deg,
            lon_deg=sol.lon_deg,
            alt_hae_m=sol.alt_hae_m,
            vel_enu_mps=sol.velocity_enu_mps,
            satellites_used=len(sol.satellites),
            dops=Dops(
                hdop=sol.dops.hdop,
                vdop=sol.dops.vdop,
                pdop=sol.dops.pdop,
                tdop=sol.dops.tdop,
                gdop=sol.dops.gdop,
            ),
            sigmas=ReceiverSigmas(
                rms_m=math.sqrt(sum(r * r for r in residuals) / len(residuals)),
                lat_m=math.sqrt(cov[1][1]),
                lon_m=math.sqrt(cov[0][0]),
                alt_m=math.sqrt(cov[2][2]),
            ),
            protocol=self.protocol,
            position_cov_enu_m2=cov,
        )

    def _sky(self, sol: SppSolution, time_s: float) -> Sky:
        used = tuple(
            Satellite(
                "GP",
                s.prn,
                elevation_deg=s.elevation_deg,
                azimuth_deg=s.azimuth_deg,
                snr_dbhz=s.snr_dbhz,
                used=True,
            )
            for s in sol.satellites
        )
        excluded = tuple(Satellite("GP", prn, used=False) for prn in sol.excluded_prns)
        return Sky(
            device=self.device,
            time_s=time_s,
            satellites=used + excluded,
            dops=Dops(
                hdop=sol.dops.hdop, vdop=sol.dops.vdop, pdop=sol.dops.pdop, gdop=sol.dops.gdop
            ),
            satellites_used=len(used),
            protocol=self.protocol,
        )

    def _count_failure(self, reason: str, text: str) -> None:
        self.counters[reason] += 1
        if reason == "no_week" and not self._warned_week:
            self._warned_week = True
            logger.warning("%s: %s", self.device, text)
        else:
            logger.debug("%s: no position: %s", self.device, text)
