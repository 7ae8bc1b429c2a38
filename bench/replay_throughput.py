"""Throughput of ``markovgps replay`` (epochs per second), against decoding alone.

The session is the simulator (``sim:?seed=3``, 1 Hz NMEA GGA+RMC+GST, unpaced) through
the daemon's decoder; the stages are measured in the same run, interleaved over
``--rounds`` rounds, medians printed as ``name: value`` lines:

* ``decode_epochs_per_s``: the source and the stream decoder alone (the peer);
* ``replay_epochs_per_s``: + the daemon's FixFilter and the summary, no output file;
* ``replay_smooth_epochs_per_s``: + recording the filter's steps and the RTS smoother;
* ``filter_share``, ``smooth_share``: the time the filter and the smoother add, as a
  fraction of the decode-only time (ratios against the peer).
"""

from __future__ import annotations

import argparse
import statistics
import time

from markovgps.core.errors import EndOfSourceError
from markovgps.daemon.commands.replay.session import SessionReplay
from markovgps.daemon.commands.replay.smoother import smooth_rows
from markovgps.daemon.commands.replay.summary import SessionSummary
from markovgps.daemon.config import DEFAULTS
from markovgps.daemon.tracking.build import filter_from_config
from markovgps.daemon.tracking.session import session_uri
from markovgps.drivers.decoder import StreamDecoder
from markovgps.drivers.sources import open_source
from markovgps.drivers.sources.base import Chunk

SIM = "sim:?seed=3"


def decode_only(epochs: int) -> float:
    source = open_source(session_uri(SIM))
    source.open()
    decoder = StreamDecoder(source.path)
    n = 0
    start = time.perf_counter()
    while n < epochs:
        try:
            item = source.read(0.25)
        except EndOfSourceError:
            break
        if isinstance(item, Chunk):
            n += sum(1 for r in decoder.feed(item.data, item.rx_time_s) if hasattr(r, "mode"))
    elapsed = time.perf_counter() - start
    source.close()
    return n / elapsed


def replay(epochs: int, smooth: bool) -> float:
    fix_filter = filter_from_config(DEFAULTS)
    session = SessionReplay(
        open_source(session_uri(SIM)), fix_filter, max_epochs=epochs, record_steps=smooth
    )
    session.open()
    start = time.perf_counter()
    rows = list(session.rows())
    if smooth:
        rows = smooth_rows(fix_filter.bank.design, rows, session.row_steps, session.steps)
    summary = SessionSummary()
    for _ in summary.observe(rows):
        pass
    elapsed = time.perf_counter() - start
    return len(rows) / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--epochs", type=int, default=3600)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    runs: dict[str, list[float]] = {"decode": [], "replay": [], "replay_smooth": []}
    for _ in range(args.rounds):
        runs["decode"].append(decode_only(args.epochs))
        runs["replay"].append(replay(args.epochs, smooth=False))
        runs["replay_smooth"].append(replay(args.epochs, smooth=True))
    rate = {name: statistics.median(values) for name, values in runs.items()}
    for name, value in rate.items():
        print(f"{name}_epochs_per_s: {value:.0f}")
    filtered = rate["decode"] / rate["replay"]
    print(f"filter_share: {filtered - 1.0:.2f}")
    print(f"smooth_share: {rate['decode'] / rate['replay_smooth'] - filtered:.2f}")


if __name__ == "__main__":
    main()
