"""Figures of ``markovgps calibrate --plots DIR`` (matplotlib, an optional extra).

* ``order_selection.png``: FPE, AIC and residual variance against AR order (paper Figure 2);
* ``poles.png``: the AR(10) poles of each axis with the unit circle (paper Figure 3);
* ``autocorrelation.png``: the sample autocorrelation with the fitted model curve;
* ``error_series.png``: the error series per axis.

Each ``*_figure`` function returns a :class:`matplotlib.figure.Figure` (no pyplot state), so
tests can inspect what was drawn before :func:`write_plots` saves it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from markovgps.core.calibration import AxisCalibration, ErrorSeries, SessionCalibration
from markovgps.core.gauss_markov_fit import gm_correlation
from markovgps.daemon.commands.plotting import INSTALL_HINT, PlotsUnavailableError

COLOURS = ("tab:blue", "tab:orange", "tab:green")
FIGURE_NAMES = ("order_selection.png", "poles.png", "autocorrelation.png", "error_series.png")


def _figure(width_in: float, height_in: float) -> Any:
    try:
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise PlotsUnavailableError(INSTALL_HINT) from exc
    return Figure(figsize=(width_in, height_in), layout="constrained")


def order_selection_figure(axes: Sequence[AxisCalibration]) -> Any:
    """FPE, AIC and residual variance against order, one line per axis (Figure 2)."""
    fig = _figure(11.0, 3.6)
    panels = fig.subplots(1, 3)
    for axis, colour in zip(axes, COLOURS, strict=False):
        orders = np.array([f.order for f in axis.ar.fits])
        label = f"{axis.name} ({axis.ar_period_s:g} s)"
        panels[0].semilogy(orders, axis.ar.fpe_m2, "o-", color=colour, ms=3, label=label)
        panels[1].plot(orders, axis.ar.aic, "o-", color=colour, ms=3, label=label)
        panels[2].semilogy(orders, axis.ar.residual_var_m2, "o-", color=colour, ms=3, label=label)
        knee = axis.fpe_knee_order
        panels[0].plot([knee], [axis.ar.fit(knee).fpe_m2], "kx", ms=9)
        amin = axis.aic_min_order
        panels[1].plot([amin], [axis.ar.fit(amin).aic], "kx", ms=9)
    for panel, title in zip(
        panels, ("FPE (m^2), x = knee", "AIC, x = minimum", "residual variance (m^2)"), strict=True
    ):
        panel.set_xlabel("AR order")
        panel.set_title(title)
        panel.grid(True, alpha=0.3)
    panels[0].legend(fontsize="small")
    return fig


def poles_figure(axes: Sequence[AxisCalibration]) -> Any:
    """The AR poles of each axis in the z-plane with the unit circle; dominant pair ringed."""
    fig = _figure(5.5, 5.5)
    ax = fig.subplots()
    theta = np.linspace(0.0, 2.0 * np.pi, 721)
    ax.plot(np.cos(theta), np.sin(theta), "k-", lw=0.8, label="unit circle")
    for axis, colour in zip(axes, COLOURS, strict=False):
        ax.plot(
            axis.poles.real,
            axis.poles.imag,
            "x",
            color=colour,
            label=f"{axis.name} AR({axis.pole_order}) at {axis.ar_period_s:g} s",
        )
        ax.plot(axis.dominant.real, axis.dominant.imag, "o", mfc="none", color=colour, ms=11)
    ax.set_aspect("equal")
    ax.set_xlabel("real")
    ax.set_ylabel("imaginary")
    ax.set_title("AR poles (circled: dominant pair)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small", loc="lower left")
    return fig


def autocorrelation_figure(axes: Sequence[AxisCalibration]) -> Any:
    """Sample autocovariance and the fitted sigma_u^2 exp(-beta tau)(1 + beta tau)."""
    fig = _figure(7.0, 4.5)
    ax = fig.subplots()
    for axis, colour in zip(axes, COLOURS, strict=False):
        lags = axis.autocov.lags_s
        gm = axis.gm
        ax.plot(lags, axis.autocov.acov_m2, "-", color=colour, lw=1.0, label=f"{axis.name} sample")
        model = gm.sigma_u_m**2 * gm_correlation(lags, gm.beta_per_s)
        ax.plot(lags, model, "--", color=colour, lw=1.5, label=f"{axis.name} fit")
        if gm.tau_star_s is not None:
            ax.axvline(gm.tau_star_s, color=colour, lw=0.6, ls=":")
    ax.set_xlabel("lag (s)")
    ax.set_ylabel("autocovariance (m^2)")
    ax.set_title("autocorrelation and Gauss-Markov fit (dotted: measured tau*)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    return fig


def error_series_figure(errors: ErrorSeries) -> Any:
    """The error of each axis about the reference against time."""
    grid = errors.grid
    fig = _figure(10.0, 6.5)
    panels = fig.subplots(len(errors.axes), 1, sharex=True)
    hours = (np.arange(grid.valid.size) * grid.dt_s) / 3600.0
    for i, (panel, name) in enumerate(zip(panels, errors.axes, strict=True)):
        panel.plot(hours, grid.values[:, i], "-", color=COLOURS[i % 3], lw=0.5)
        panel.set_ylabel(f"{name} (m)")
        panel.grid(True, alpha=0.3)
    panels[-1].set_xlabel("time since first fix (h)")
    panels[0].set_title(f"error about the reference ({errors.frame})")
    return fig


def figures(result: SessionCalibration) -> dict[str, Any]:
    """File name -> figure, for every figure of the report."""
    drawn = (
        order_selection_figure(result.axes),
        poles_figure(result.axes),
        autocorrelation_figure(result.axes),
        error_series_figure(result.errors),
    )
    return dict(zip(FIGURE_NAMES, drawn, strict=True))


def write_plots(result: SessionCalibration, directory: Path) -> list[Path]:
    """Write every figure into ``directory`` (created if needed); returns the paths."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in figures(result).items():
        path = directory / name
        fig.savefig(path, dpi=100)
        paths.append(path)
    return paths
