"""Where an epoch's latency goes in the daemon: its event-loop stages, paced at 10 Hz and hot.

The stages ``markovgps run`` executes between a chunk's arrival and the TPV's write, called
in-process on the stream of ``bench/latency.py`` (GGA + RMC + GST, 10 Hz): ``decode``
(:class:`~markovgps.drivers.decoder.StreamDecoder` ``feed`` of the epoch's bytes), ``filter``
(:meth:`~markovgps.daemon.tracking.fix_filter.FixFilter.process`), ``tpv`` (``gpsd_json.tpv_object``
with the filter's uncertainty: eph and sep included) and ``encode`` (``encode_line``). Two
parts of ``filter`` are also timed alone on the same epoch: ``to_enu`` (the fix into the local
frame) and ``to_geodetic`` (the smoothed position back), in plain floats as the filter converts
(``LocalFrame.enu_of`` / ``geodetic_of``).

Each stage is timed twice in the same run: ``paced`` (one epoch every 100 ms, as live: the
caches are cold each time) and ``hot`` (back to back, as micro-benchmarks run). Prints
``<stage>_{paced,hot}_median_us`` and ``<stage>_paced_to_hot`` lines, the sum of the stages,
and ``first_tpv_ms``: the first ``tpv_object`` of the process (it builds the eph/sep tables).

Run: ``.venv/bin/python bench/latency_stages.py [--epochs 200]`` (about epochs / 10 s).
"""

from __future__ import annotations

import argparse
import math
import random
import statistics
import time
from collections.abc import Callable
from pathlib import Path

from latency import epoch_bytes

from markovgps.daemon.config import Overrides, load_daemon_config
from markovgps.daemon.service import gpsd_json
from markovgps.daemon.tracking.build import filter_from_config
from markovgps.drivers.decoder import StreamDecoder
from markovgps.drivers.epoch import Epoch

DEVICE = "/dev/pts/0"
CONFIG = Path(__file__).resolve().parent.parent / "config" / "markovgps.toml"
STAGES = ("decode", "filter", "to_enu", "to_geodetic", "tpv", "encode")
WARMUP_EPOCHS = 100


def run(chunks: list[bytes], pause_s: float) -> tuple[dict[str, list[float]], float]:
    """Stage times (us) over ``chunks``, sleeping ``pause_s`` between epochs; first tpv (ms)."""
    fix_filter = filter_from_config(load_daemon_config(CONFIG, Overrides()))
    decoder = StreamDecoder(DEVICE)
    times: dict[str, list[float]] = {name: [] for name in STAGES}
    first_tpv_ms = math.nan
    clock = time.perf_counter
    for index, chunk in enumerate(chunks):
        t0 = clock()
        epochs = [r for r in decoder.feed(chunk) if isinstance(r, Epoch)]
        t1 = clock()
        if not epochs:
            continue
        smoothed = fix_filter.process(epochs[0])
        t2 = clock()
        frame = fix_filter.frame
        fix = smoothed.epoch
        if frame is not None and fix.lat_deg is not None and fix.lon_deg is not None:
            frame.enu_of(fix.lat_deg, fix.lon_deg, fix.alt_hae_m or 0.0)
        t3 = clock()
        if frame is not None:
            frame.geodetic_of(1.0, 2.0, 0.5)
        t4 = clock()
        tpv = gpsd_json.tpv_object(fix, device=DEVICE, uncertainty=smoothed.uncertainty)
        t5 = clock()
        gpsd_json.encode_line(tpv)
        t6 = clock()
        if math.isnan(first_tpv_ms):
            first_tpv_ms = (t5 - t4) * 1e3
        if index >= WARMUP_EPOCHS:
            for name, (a, b) in zip(
                STAGES, ((t0, t1), (t1, t2), (t2, t3), (t3, t4), (t4, t5), (t5, t6)), strict=True
            ):
                times[name].append((b - a) * 1e6)
        if pause_s:
            time.sleep(pause_s)
    return times, first_tpv_ms


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--epochs", type=int, default=200, help="measured epochs per mode")
    args = parser.parse_args()
    rng = random.Random(1)
    start_s = float(math.floor(time.time()))
    count = WARMUP_EPOCHS + args.epochs
    chunks = [epoch_bytes(start_s + i * 0.1, rng) for i in range(count)]
    paced, first_tpv_ms = run(chunks, 0.1)
    hot, _ = run(chunks, 0.0)
    median: Callable[[list[float]], float] = statistics.median
    for name in STAGES:
        p, h = median(paced[name]), median(hot[name])
        print(f"{name}_paced_median_us: {p:.1f}")
        print(f"{name}_hot_median_us: {h:.1f}")
        print(f"{name}_paced_to_hot: {p / h:.2f}")
    on_path = ("decode", "filter", "tpv", "encode")  # to_enu / to_geodetic are inside filter
    print(f"sum_paced_median_us: {sum(median(paced[n]) for n in on_path):.1f}")
    print(f"sum_hot_median_us: {sum(median(hot[n]) for n in on_path):.1f}")
    print(f"first_tpv_ms: {first_tpv_ms:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
