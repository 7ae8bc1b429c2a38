"""Peak memory of ``markovgps replay --smooth`` against the plain replay, on a long session.

The session is the simulator (``--session``, default ``sim:?motion=drive&seed=1``: 1 Hz
NMEA GGA+RMC+GST, unpaced), ``--hours`` of it (default 24: 86,400 epochs), through the
default configuration's filter (the robust tracker: its recorded forward pass is what
``--smooth`` holds, in a StepLog). Each replay runs as ``markovgps replay`` in a process of
its own, started by a small Python parent that reports its child's peak resident set size
(``resource.getrusage(RUSAGE_CHILDREN).ru_maxrss``), so one run's memory cannot hide
another's. Printed as ``name: value`` lines:

* ``replay_peak_rss_mb``: the plain replay (the peer: decoder, filter, summary);
* ``replay_smooth_peak_rss_mb``: the same replay with ``--smooth``;
* ``smooth_extra_bytes_per_epoch``: what smoothing adds, per epoch;
* ``smooth_over_plain``: the ratio of the two peaks.

Target (issue 11): a 24 h, 1 Hz session with ``--smooth`` within 300 MB.
"""

from __future__ import annotations

import argparse
import subprocess
import sys

SIM = "sim:?motion=drive&seed=1"
PARENT = (
    "import resource, subprocess, sys\n"
    "done = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL)\n"
    "print(done.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n"
)


def peak_rss_kib(session: str, epochs: int, smooth: bool) -> int:
    """Peak RSS (KiB, Linux's unit of ru_maxrss) of one replay of ``epochs`` epochs."""
    replay = [sys.executable, "-m", "markovgps.daemon.commands.cli", "--log-level", "warning"]
    replay += ["replay", session, "--max-epochs", str(epochs), *(["--smooth"] if smooth else [])]
    out = subprocess.run(
        [sys.executable, "-c", PARENT, *replay], capture_output=True, text=True, check=True
    ).stdout.split()
    if out[0] != "0":
        raise SystemExit(f"replay failed with status {out[0]}")
    return int(out[1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=24.0, help="session length (1 Hz)")
    parser.add_argument("--session", default=SIM, help="the replayed session (a sim: URI)")
    args = parser.parse_args()
    epochs = round(args.hours * 3600)
    from markovgps.daemon.config import DEFAULTS
    from markovgps.daemon.tracking.build import filter_from_config

    plain = peak_rss_kib(args.session, epochs, smooth=False)
    smooth = peak_rss_kib(args.session, epochs, smooth=True)
    print(f"session: {args.session}")
    print(f"filter: {type(filter_from_config(DEFAULTS).bank).__name__}")
    print(f"epochs: {epochs}")
    print(f"replay_peak_rss_mb: {plain / 1024:.1f}")
    print(f"replay_smooth_peak_rss_mb: {smooth / 1024:.1f}")
    print(f"smooth_extra_bytes_per_epoch: {(smooth - plain) * 1024 / epochs:.0f}")
    print(f"smooth_over_plain: {smooth / plain:.2f}")


if __name__ == "__main__":
    main()
