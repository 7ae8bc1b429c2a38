"""The GNSS values single-point positioning works on, whatever the receiver format.

Drivers produce them (Trimble RT17 and 0x55 records, RINEX observation and
navigation files); :mod:`markovgps.core.gnss` computes positions from them. No
I/O here.

* :class:`GpsEphemeris`: one GPS satellite's broadcast ephemeris in IS-GPS-200
  units (angles in radians; Trimble's semicircles are converted by its decoder).
* :class:`IonUtc`: the broadcast Klobuchar and GPS-UTC parameters.
* :class:`SatelliteObservation` / :class:`ObservationEpoch`: the code, Doppler and
  signal strength of every satellite tracked at one receive time.

Units are in the field names.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class GpsEphemeris:
    """0x55 subtype 1: one GPS satellite's broadcast ephemeris, in ICD-GPS-200 units.

    Angles and their rates are radians (Trimble sends semicircles; converted x pi).
    ``week`` is the ephemeris week as sent, ``tow_s`` the transmission time of
    week. ``flags`` is the raw 32-bit word; the decoded bits follow it.
    """

    prn: int
    week: int
    iodc: int
    iode: int
    tow_s: int
    toc_s: int
    toe_s: int
    tgd_s: float
    af2_s_per_s2: float
    af1_s_per_s: float
    af0_s: float
    crs_m: float
    delta_n_rad_per_s: float
    m0_rad: float
    cuc_rad: float
    eccentricity: float
    cus_rad: float
    sqrt_a_sqrt_m: float
    cic_rad: float
    omega0_rad: float
    cis_rad: float
    i0_rad: float
    crc_m: float
    omega_rad: float
    omega_dot_rad_per_s: float
    idot_rad_per_s: float
    flags: int

    @property
    def l2_p_data_flag(self) -> int:
        """Flags bit 0: the L2 P-code data flag (subframe 1 word 4 bit 1)."""
        return self.flags & 0x1

    @property
    def l2_codes(self) -> int:
        """Flags bits 1-2: codes on L2 (1 P code, 2 C/A code)."""
        return (self.flags >> 1) & 0x3

    @property
    def health(self) -> int:
        """Flags bits 4-9: the 6-bit SV health word."""
        return (self.flags >> 4) & 0x3F

    @property
    def fit_interval_flag(self) -> int:
        """Flags bit 10: curve-fit interval flag (0: 4 hours)."""
        return (self.flags >> 10) & 0x1

    @property
    def ura_index(self) -> int:
        """Flags bits 11-14: user range accuracy index."""
        return (self.flags >> 11) & 0xF


@dataclass(frozen=True, slots=True)
class IonUtc:
    """0x55 subtype 3: Klobuchar ionosphere and GPS-UTC parameters.

    ``alpha`` is (s, s/semicircle, s/semicircle^2, s/semicircle^3), ``beta`` the
    same powers in seconds; UTC = GPS - (``delta_t_ls_s`` + ``a0_s`` + ``a1_s_per_s``
    x (t - ``tot_s``)). Week numbers are the broadcast 8-bit values.
    """

    alpha: tuple[float, float, float, float]
    beta: tuple[float, float, float, float]
    a0_s: float
    a1_s_per_s: float
    tot_s: float
    delta_t_ls_s: float
    delta_t_lsf_s: float
    ion_time_s: float
    wn_t: int
    wn_lsf: int
    dn: int


@dataclass(frozen=True, slots=True)
class SatelliteObservation:
    """One GPS satellite's measurements at one receive time; ``None`` where not measured.

    ``c1_m`` is the L1 C/A pseudorange, ``p1_m``/``p2_m`` the P(Y) code ranges on
    L1/L2, ``d1_hz`` the L1 Doppler (positive for an approaching satellite, the
    RINEX sign), ``snr1_dbhz`` the L1 carrier-to-noise density.
    """

    prn: int
    c1_m: float | None = None
    p1_m: float | None = None
    p2_m: float | None = None
    d1_hz: float | None = None
    snr1_dbhz: float | None = None


@dataclass(frozen=True, slots=True)
class ObservationEpoch:
    """All GPS satellites measured at one receive time.

    ``gps_week`` and ``receive_tow_s`` are the receive time by the receiver's clock
    (GPS week and seconds of week, not corrected for the receiver clock bias);
    ``gps_week`` is None when the source does not know it (RT17 alone carries no
    week): a position cannot be computed then.
    """

    gps_week: int | None
    receive_tow_s: float
    satellites: tuple[SatelliteObservation, ...]
