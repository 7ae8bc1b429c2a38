"""The plots of ``markovgps evaluate --plots DIR`` (matplotlib, optional).

* ``error_<axis>.png`` per east/north/up: the error of raw, filtered and smoothed against
  time, with the filtered and smoothed +-1.96-sigma bands (their 95 % interval);
* ``track.png``: the horizontal positions of truth, raw, filtered and smoothed in the local
  frame (metres east/north of the first true position);
* ``horizontal_error.png``: the horizontal error of each series against time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from markovgps.core.evaluation import AXES
from markovgps.daemon.commands.plotting import pyplot

from .report import Evaluation

Z95 = 1.959964  # the two-sided 95 % quantile of N(0, 1)
COLOURS = {"raw": "0.6", "filtered": "tab:blue", "smoothed": "tab:green", "baseline": "tab:red"}


def write_plots(ev: Evaluation, directory: Path) -> list[Path]:
    """Write the plots into ``directory`` (created); the paths written."""
    plt = pyplot()
    directory.mkdir(parents=True, exist_ok=True)
    m = ev.series
    t_min = (m.time_s - m.time_s[0]) / 60.0
    written: list[Path] = []
    for i, axis in enumerate(AXES):
        fig, ax = plt.subplots(figsize=(11, 4))
        for name in ("raw", "filtered", "smoothed"):
            if name not in m.fixes:
                continue
            err = m.fixes[name][:, i] - m.truth[:, i]
            ax.plot(t_min, err, lw=0.7, color=COLOURS[name], label=name)
            sigma = m.sigmas.get(name)
            if sigma is not None and np.isfinite(sigma[:, i]).any():
                band = Z95 * sigma[:, i]
                ax.fill_between(
                    t_min, -band, band, color=COLOURS[name], alpha=0.15, lw=0,
                    label=f"{name} +-1.96 sigma",
                )  # fmt: skip
        ax.axhline(0.0, color="k", lw=0.5)
        errs = np.concatenate([np.abs(m.fixes[n][:, i] - m.truth[:, i]) for n in m.fixes])
        errs = errs[np.isfinite(errs)]
        if errs.size:  # the errors in view, not the sigma of a fresh start
            ax.set_ylim(-1.2 * float(np.max(errs)), 1.2 * float(np.max(errs)))
        ax.set_xlabel("minutes from the first matched epoch")
        ax.set_ylabel(f"{axis} error (m)")
        ax.set_title(f"{axis} error against {ev.truth}", fontsize=9)
        ax.legend(fontsize=8, loc="upper right")
        path = directory / f"error_{axis}.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        written.append(path)
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.plot(m.truth[:, 0], m.truth[:, 1], color="k", lw=1.0, label="truth")
    for name in ("raw", "filtered", "smoothed"):
        if name in m.fixes:
            f = m.fixes[name]
            ax.plot(f[:, 0], f[:, 1], ".", ms=1.5, color=COLOURS[name], label=name)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(fontsize=8, markerscale=6)
    path = directory / "track.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    written.append(path)
    fig, ax = plt.subplots(figsize=(11, 4))
    for name in ("raw", "filtered", "smoothed", "baseline"):
        if name in m.fixes:
            d = np.hypot(*(m.fixes[name][:, :2] - m.truth[:, :2]).T)
            ax.plot(t_min, d, lw=0.7, color=COLOURS[name], label=name)
    ax.set_xlabel("minutes from the first matched epoch")
    ax.set_ylabel("horizontal error (m)")
    ax.legend(fontsize=8)
    path = directory / "horizontal_error.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    written.append(path)
    return written
