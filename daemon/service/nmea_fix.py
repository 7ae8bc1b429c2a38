"""NMEA-0183 sentences built from a (smoothed) fix, for NMEA-only consumers.

:func:`fix_sentences` writes GGA, RMC and, when an uncertainty is known, GST for one epoch
(a filtered epoch, as for :func:`markovgps.daemon.service.gpsd_json.tpv_object`), with the sentence
writers of :mod:`markovgps.drivers.nmea_out`.
"""

from __future__ import annotations

import math

from markovgps.daemon.tracking.fix import FixUncertainty
from markovgps.drivers.epoch import Epoch, FixMode, FixStatus
from markovgps.drivers.nmea_out import gga_sentence, gst_sentence, rmc_sentence

_GGA_QUALITY = {
    FixStatus.DGPS: 2,
    FixStatus.PPS_FIX: 3,
    FixStatus.RTK_FIXED: 4,
    FixStatus.RTK_FLOAT: 5,
    FixStatus.DEAD_RECKONING: 6,
    FixStatus.GNSS_DR: 6,
    FixStatus.SIMULATED: 8,
}
_RMC_MODE = {
    FixStatus.DGPS: "D",
    FixStatus.RTK_FIXED: "R",
    FixStatus.RTK_FLOAT: "F",
    FixStatus.DEAD_RECKONING: "E",
    FixStatus.GNSS_DR: "E",
    FixStatus.SIMULATED: "S",
}


def fix_sentences(epoch: Epoch, uncertainty: FixUncertainty | None = None) -> bytes:
    """GGA + RMC (+ GST with ``uncertainty``) for ``epoch``; empty without a time."""
    if epoch.time_s is None:
        return b""
    has_fix = epoch.has_position
    quality = _GGA_QUALITY.get(epoch.status, 1) if has_fix else 0
    _, alt_msl, _ = epoch.heights_m()
    lat = epoch.lat_deg if has_fix else None
    lon = epoch.lon_deg if has_fix else None
    out = gga_sentence(
        time_s=epoch.time_s,
        lat_deg=lat,
        lon_deg=lon,
        quality=quality,
        alt_msl_m=alt_msl if epoch.mode >= FixMode.FIX_3D else None,
        geoid_sep_m=epoch.geoid_sep_m,
        satellites_used=epoch.satellites_used,
        hdop=epoch.dops.hdop if epoch.dops else None,
    )
    out += rmc_sentence(
        time_s=epoch.time_s,
        valid=has_fix,
        lat_deg=lat,
        lon_deg=lon,
        speed_mps=epoch.speed_mps,
        track_deg=epoch.track_deg,
        mode=_RMC_MODE.get(epoch.status, "A"),
    )
    if uncertainty is not None and has_fix:
        var_major, var_minor = uncertainty.horizontal_principal_variances_m2()
        var_e, var_n = uncertainty.sigma_e_m**2, uncertainty.sigma_n_m**2
        orient_deg = math.degrees(0.5 * math.atan2(2.0 * uncertainty.cov_en_m2, var_n - var_e))
        out += gst_sentence(
            time_s=epoch.time_s,
            major_m=math.sqrt(var_major),
            minor_m=math.sqrt(var_minor),
            orient_deg=orient_deg % 180.0,
            sigma_lat_m=uncertainty.sigma_n_m,
            sigma_lon_m=uncertainty.sigma_e_m,
            sigma_alt_m=uncertainty.sigma_u_m,
        )
    return out
