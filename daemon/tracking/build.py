"""The one place a filter is built from a configuration.

:func:`filter_from_config` gives the :class:`~markovgps.daemon.tracking.fix_filter.FixFilter`
the daemon runs, and every command that filters (replay, evaluate) uses the same call, so
an offline run gives exactly the fixes the daemon would serve.
"""

from __future__ import annotations

from markovgps.core.adaptive import AdaptiveConfig
from markovgps.daemon.config import Config, bank_design, gst_scaler, tracker_design
from markovgps.daemon.tracking.fix_filter import FilterSettings, FixFilter


def filter_settings(cfg: Config) -> FilterSettings:
    """The :class:`FilterSettings` of a configuration."""
    f, fr = cfg.filter, cfg.frame
    reference = None
    if fr.reference.value == "fixed":
        assert fr.lat_deg is not None and fr.lon_deg is not None
        reference = (fr.lat_deg, fr.lon_deg, fr.alt_m or 0.0)
    return FilterSettings(
        gate_probability=f.gate_probability if f.gate else None,
        outage_limit_s=f.outage_limit_s,
        reject_streak_reset=f.reject_streak_reset,
        rtk_passthrough=f.rtk_passthrough,
        reset_on_quality_change=f.reset_on_quality_change,
        reanchor_distance_m=fr.reanchor_distance_m,
        reference=reference,
    )


def filter_from_config(cfg: Config) -> FixFilter:
    """A fresh :class:`FixFilter` for ``cfg`` (self-calibrating when
    ``filter.error.source = "adaptive"``, seeded with the configured error models)."""
    scaler = gst_scaler(cfg)
    if not cfg.measurement.use_gst:
        scaler.lo = scaler.hi = 1.0
    err = cfg.filter.error
    adaptive = None
    if err.source.value == "adaptive":
        adaptive = AdaptiveConfig(
            beta_range_per_s=err.adaptive_beta_range_per_s,
            sigma_u_range_m=err.adaptive_sigma_u_range_m,
        )
    tracker = tracker_design(cfg) if adaptive is None else None
    return FixFilter(bank_design(cfg), scaler, filter_settings(cfg), adaptive, tracker)
