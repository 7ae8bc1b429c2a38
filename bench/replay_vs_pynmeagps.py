"""Replay a synthetic 24 h, 1 Hz NMEA session through the daemon's decoder and through pynmeagps.

Generates GGA + RMC + GSA + GST for every second (a seeded random walk), then measures in the
same run:

* ``ours``: :class:`markovgps.drivers.decoder.StreamDecoder` fed in 4 KiB chunks (framing,
  checksum, parsing, epoch assembly: the daemon's whole hot path up to the Epoch);
* ``pynmeagps``: ``NMEAReader.parse`` on each sentence alone (no framing, no assembly).

Prints ``name: value`` lines; ``ratio_ours_to_pynmeagps`` below 1 means ours is faster.
Usage: ``.venv/bin/python bench/replay_vs_pynmeagps.py [--hours 24]``.
"""

from __future__ import annotations

import argparse
import random
import time
from functools import reduce
from operator import xor

from pynmeagps import VALCKSUM, NMEAReader

from markovgps.drivers.decoder import StreamDecoder
from markovgps.drivers.epoch import Epoch

CHUNK_BYTES = 4096


def sentence(body: str) -> bytes:
    return f"${body}*{reduce(xor, body.encode(), 0):02X}\r\n".encode()


def ddmm(value_deg: float, width: int) -> str:
    degrees = int(abs(value_deg))
    minutes = (abs(value_deg) - degrees) * 60.0
    return f"{degrees:0{width}d}{minutes:010.7f}"


def session(hours: float, seed: int = 1) -> list[bytes]:
    rng = random.Random(seed)
    lat, lon, alt = 44.0688674, -121.3141093, 1117.06
    out = []
    for second in range(int(hours * 3600)):
        lat += rng.gauss(0.0, 1e-7)
        lon += rng.gauss(0.0, 1e-7)
        alt += rng.gauss(0.0, 0.01)
        day = 1 + second // 86_400
        hh, mm, ss = (second // 3600) % 24, (second // 60) % 60, second % 60
        tod = f"{hh:02d}{mm:02d}{ss:02d}.00"
        lat_text, lon_text = ddmm(lat, 2), ddmm(lon, 3)
        out.append(
            sentence(f"GPGGA,{tod},{lat_text},N,{lon_text},W,1,09,0.9,{alt:.3f},M,-22.1,M,,")
        )
        out.append(
            sentence(f"GPRMC,{tod},A,{lat_text},N,{lon_text},W,0.02,123.4,{day:02d}0326,,,A")
        )
        out.append(sentence("GPGSA,A,3,02,05,07,09,13,15,18,20,30,,,,1.6,0.9,1.3"))
        out.append(sentence(f"GPGST,{tod},1.2,0.9,0.7,35.0,0.8,0.7,1.6"))
    return out


def run_ours(stream: bytes) -> tuple[float, int]:
    decoder = StreamDecoder("bench")
    epochs = 0
    start = time.perf_counter()
    for pos in range(0, len(stream), CHUNK_BYTES):
        for report in decoder.feed(stream[pos : pos + CHUNK_BYTES]):
            epochs += isinstance(report, Epoch)
    epochs += sum(isinstance(r, Epoch) for r in decoder.flush())
    return time.perf_counter() - start, epochs


def run_pynmeagps(sentences: list[bytes]) -> float:
    parse = NMEAReader.parse
    start = time.perf_counter()
    for raw in sentences:
        parse(raw, validate=VALCKSUM)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=24.0)
    args = parser.parse_args()
    sentences = session(args.hours)
    stream = b"".join(sentences)
    ours_s, epochs = run_ours(stream)
    theirs_s = run_pynmeagps(sentences)
    count = len(sentences)
    print(f"hours: {args.hours:g}")
    print(f"sentences: {count}")
    print(f"bytes: {len(stream)}")
    print(f"epochs_ours: {epochs}")
    print(f"ours_s: {ours_s:.3f}")
    print(f"pynmeagps_s: {theirs_s:.3f}")
    print(f"ours_us_per_sentence: {1e6 * ours_s / count:.2f}")
    print(f"pynmeagps_us_per_sentence: {1e6 * theirs_s / count:.2f}")
    print(f"ratio_ours_to_pynmeagps: {ours_s / theirs_s:.3f}")


if __name__ == "__main__":
    main()
