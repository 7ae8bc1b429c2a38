"""Run time of ``markovgps calibrate`` on a 24 h, 1 Hz static session (86,400 epochs x 3 axes).

The session is simulated (the paper's Table 2 values, 0.5/0.75/1 m of white noise) and
written as CSV. Prints ``name: value`` lines:

* ``calibrate_cli_s``: the whole command (``markovgps calibrate FILE --json``) in a fresh
  process: start-up, reading the CSV, all fits, JSON;
* ``calibrate_plots_cli_s``: the same with ``--plots DIR``;
* ``calibrate_core_s``: :func:`markovgps.core.calibration.calibrate_session` alone, in process;
* ``load_csv_s``: reading the CSV alone (``load_fixes``), the peer;
* ``cli_over_load``, ``core_over_load``: the ratios.

Each figure is the median over ``--rounds`` rounds, peers interleaved.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from gm_series import static_session, write_session_csv

from markovgps.core.calibration import calibrate_session, error_series
from markovgps.daemon.commands.calibrate.command import load_fixes

MARKOVGPS = str(Path(sys.executable).with_name("markovgps"))


def _timed_process(args: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run([MARKOVGPS, *args], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    """Measure and print."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        csv_path = Path(tmp) / "session_24h.csv"
        times, enu = static_session(np.random.default_rng(1), 86_400)
        write_session_csv(str(csv_path), times, enu)
        cli, plots, core, load = [], [], [], []
        for i in range(args.rounds):
            start = time.perf_counter()
            fixes = load_fixes(str(csv_path))
            load.append(time.perf_counter() - start)
            t, lat, lon, alt = (np.array(c) for c in zip(*fixes, strict=True))
            start = time.perf_counter()
            calibrate_session(error_series(t, lat, lon, alt))
            core.append(time.perf_counter() - start)
            cli.append(_timed_process(["calibrate", str(csv_path), "--json"]))
            plot_dir = str(Path(tmp) / f"plots{i}")
            plots.append(_timed_process(["calibrate", str(csv_path), "--plots", plot_dir]))
    med = {
        name: statistics.median(v)
        for name, v in (("cli", cli), ("plots", plots), ("core", core), ("load", load))
    }
    print("epochs: 86400")
    print(f"calibrate_cli_s: {med['cli']:.2f}")
    print(f"calibrate_plots_cli_s: {med['plots']:.2f}")
    print(f"calibrate_core_s: {med['core']:.2f}")
    print(f"load_csv_s: {med['load']:.2f}")
    print(f"cli_over_load: {med['cli'] / med['load']:.2f}")
    print(f"core_over_load: {med['core'] / med['load']:.2f}")


if __name__ == "__main__":
    main()
