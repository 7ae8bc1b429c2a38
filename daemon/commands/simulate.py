"""``markovgps simulate``: the filters compared on seeded simulated sessions.

Prints a table like the paper's Table 3 with each filter's exact expected RMS
beside the achieved one, or (``--json``) one JSON object. See
:mod:`markovgps.core.studies.comparison` for the scenarios and the filters.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from markovgps.core.studies.adaptive_study import ADAPTIVE_SCENARIOS
from markovgps.core.studies.comparison import AXES, FILTERS, SCENARIOS, Comparison, compare
from markovgps.daemon.commands.plotting import PlotsUnavailableError, pyplot

# Table 3 of the paper (standard deviations, m; its caption says variance).
PAPER_TABLE3 = {
    "raw": (20.5310, 41.2254, 37.0490),
    "standard": (13.4909, 32.7925, 18.3048),
    "augmented": (4.4185, 14.5347, 15.8803),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``markovgps simulate``."""
    parser.add_argument(
        "--scenario",
        default="quasi-static",
        choices=sorted(SCENARIOS) + sorted(ADAPTIVE_SCENARIOS),
        help="the simulated setting (default: quasi-static, the paper's); adaptive-*: the "
        "self-calibrating filter, 6 h runs",
    )
    parser.add_argument("--seeds", type=int, default=50, help="number of seeds (default: 50)")
    parser.add_argument("--seed", type=int, default=1, help="the first seed (default: 1)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plot", type=Path, metavar="FILE.png", help="error waveforms (seed 1)")


def to_json(result: Comparison) -> dict[str, object]:
    """The ``--json`` object."""
    sc = result.scenario
    axes: dict[str, object] = {}
    for axis, scores in result.scores.items():
        entry: dict[str, object] = {}
        for name in FILTERS:
            s = scores[name]
            if name == "raw":
                entry[name] = {"rms_m": s.rms_m, "rms_se_m": s.rms_se_m}
            else:
                entry[name] = {
                    "rms_m": s.rms_m,
                    "predicted_rms_m": s.predicted_rms_m,
                    "nees": s.nees,
                    "rms_se_m": s.rms_se_m,
                    "nees_se": s.nees_se,
                }
        axes[axis] = entry
    return {
        "scenario": sc.name,
        "seeds": result.seeds,
        "epochs": sc.epochs,
        "window_s": [sc.window_s[0], sc.window_s[1]],
        "axes": axes,
    }


def format_table(result: Comparison) -> str:
    """The human-readable table: achieved RMS (predicted RMS) and NEES per axis."""
    sc = result.scenario
    lines = [
        f"scenario {sc.name}: {sc.description}",
        f"{result.seeds} seeds x {sc.epochs} epochs at {sc.dt_s:g} s; RMS of the position error "
        f"over t in [{sc.window_s[0]:g}, {sc.window_s[1]:g}) s, pooled over seeds",
        "",
        "RMS position error (m): achieved +/- its standard error over seeds, [exact expected];",
        "NEES: mean of error^2 / the filter's own variance (1 = the filter's covariance is honest)",
        f"{'filter':<15}" + "".join(f"{a + ' rms':>25}{a + ' NEES':>9}" for a in AXES),
    ]
    for name in FILTERS:
        row = f"{name:<15}"
        for axis in AXES:
            s = result.scores[axis][name]
            row += f"{s.rms_m:7.2f} +/-{s.rms_se_m:5.2f} [{s.predicted_rms_m or 0.0:6.2f}]"
            row += f"{s.nees:9.2f}" if s.nees is not None else " " * 9
        lines.append(row)
    ratio = [result.scores[a]["augmented"].rms_m / result.scores[a]["raw"].rms_m for a in AXES]
    tuned = ", ".join(f"{v:.0f}" for v in result.tuned_position_sigma_m)
    lines += [
        "",
        "augmented / raw: " + ", ".join(f"{r:.2f}" for r in ratio),
        f"standard_tuned: the 2-state filter with its position sigma tuned to {tuned} m "
        "(minimum of its exact expected error; the designer's choice is sqrt(sigma_u^2 + 3^2)).",
        "standard: its NEES far above 1 says its own covariance is wildly optimistic, it calls the",
        "  correlated error white; judge it by the [exact expected] column, not by its P.",
        "",
        "The paper's Table 3 (one unknown trajectory, no seed; sigma, m):",
    ]
    for name, vals in PAPER_TABLE3.items():
        lines.append(f"  {name:<13}" + "".join(f"{v:22.2f}{'':9}" for v in vals))
    lines.append(
        "  Its standard filter is the untuned one; against standard_tuned the augmented filter's"
    )
    lines.append("  gain is small. Its gain over raw holds only for a static or slow antenna.")
    return "\n".join(lines)


def write_plot(result: Comparison, path: Path) -> None:
    """Error waveforms of the first seed, raw against each filter (the paper's Figure 4)."""
    plt = pyplot()
    traces = result.traces
    t_min = [i * result.scenario.dt_s / 60.0 for i in range(result.scenario.epochs)]
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    for a, axis in enumerate(AXES):
        ax = axes[a]
        for name in FILTERS:
            ax.plot(t_min, traces[name][:, a], label=name, lw=0.8 if name == "raw" else 1.2)
        ax.set_ylabel(f"{axis} error (m)")
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=5, fontsize="small")
    axes[-1].set_xlabel("time (min)")
    fig.suptitle(f"markovgps simulate --scenario {result.scenario.name}: seed {result.seeds and 1}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    """Run the comparison and print it."""
    if args.seeds < 1:
        print("markovgps simulate: --seeds must be at least 1", file=sys.stderr)
        return 2
    if args.scenario in ADAPTIVE_SCENARIOS:
        return run_adaptive(args)
    scenario = SCENARIOS[args.scenario]
    result = compare(scenario, list(range(args.seed, args.seed + args.seeds)))
    if args.json:
        print(json.dumps(to_json(result)))
    else:
        print(format_table(result))
    if args.plot is not None:
        try:
            write_plot(result, args.plot)
        except PlotsUnavailableError as exc:
            print(f"markovgps simulate: {exc}", file=sys.stderr)
            return 1
    return 0


def run_adaptive(args: argparse.Namespace) -> int:
    """``--scenario adaptive-*``: the self-calibrating filter's study
    (core/studies/adaptive_study.py)."""
    from markovgps.core.studies.adaptive_study import run_study, study_json, study_table

    if args.plot is not None:
        print("markovgps simulate: --plot is not available for adaptive scenarios", file=sys.stderr)
        return 2
    base = SCENARIOS[ADAPTIVE_SCENARIOS[args.scenario]]
    study = run_study(base, list(range(args.seed, args.seed + args.seeds)))
    if args.json:
        print(json.dumps(study_json(args.scenario, study)))
    else:
        print(study_table(args.scenario, study))
    return 0
