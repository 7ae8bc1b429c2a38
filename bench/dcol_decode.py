"""How fast the DCOL decoder turns record-17 packets into measurement epochs.

Encodes a stream of 12-satellite concise record 17 epochs (L1 + L2, 3 pages
each, as a dual-frequency 4000SSi sends them) and times, in this process:
``split_frames`` over the byte stream, ``DcolDecoder.feed`` over the frames,
and, as a peer, RTKLIB's ``convbin -r rt17`` converting the same file to RINEX
(wall time of the process, so it includes start-up and RINEX writing).

Run: ``.venv/bin/python bench/dcol_decode.py [epochs]``. Prints ``name: value``.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from dcol_encode import (
    encode_record17,
    genout_frames,
    gsof_current_time,
    rawdata_frames,
)

from markovgps.drivers.dcol import DcolDecoder, split_frames
from markovgps.drivers.gsof import GsofCurrentTime
from markovgps.drivers.trimble_records import SvMeasurement


def _stream(epochs: int) -> bytes:
    out = bytearray(b"".join(genout_frames(gsof_current_time(GsofCurrentTime(0, 2100, 18, 3)), 0)))
    for k in range(epochs):
        svs = [
            SvMeasurement(
                prn=prn,
                flags1=0x71,
                flags2=0x06,
                elevation_deg=30,
                azimuth_deg=prn * 10,
                l1_snr_db=40.0,
                l1_pseudorange_m=2.1e7 + prn * 1e5 + k,
                l1_phase_cycles=-1.1e8 - k,
                l1_doppler_hz=-1000.0 + prn,
                l2_snr_db=30.0,
                l2_phase_cycles=-8.6e7 - k,
                l2_pseudorange_m=2.1e7 + prn * 1e5 + k + 3.0,
            )
            for prn in range(1, 13)
        ]
        payload = encode_record17(1000.0 * (k + 1), 0.0, svs)
        for frame in rawdata_frames(0, payload, reply=k & 0xFF, rif=1):
            out += frame
    return bytes(out)


def _best_of(repeats: int, run: Callable[[], object]) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> int:
    epochs = int(sys.argv[1]) if len(sys.argv) > 1 else 3000
    stream = _stream(epochs)
    frames, skipped = split_frames(stream)
    assert skipped == 0
    decoded: list[object] = []

    def decode() -> None:
        decoder = DcolDecoder("bench")
        decoded.clear()
        for status, kind, data in frames:
            decoded.extend(decoder.feed(status, kind, data, None))

    split_s = _best_of(3, lambda: split_frames(stream))
    decode_s = _best_of(3, decode)
    assert len(decoded) == epochs
    packets = len(frames)
    print(f"epochs: {epochs}")
    print(f"packets: {packets}")
    print(f"stream_bytes: {len(stream)}")
    print(f"split_frames_mb_per_s: {len(stream) / split_s / 1e6:.2f}")
    print(f"decode_packets_per_s: {packets / decode_s:.0f}")
    print(f"decode_epochs_per_s: {epochs / decode_s:.0f}")
    print(f"decode_us_per_epoch: {decode_s / epochs * 1e6:.1f}")
    total_s = split_s + decode_s
    print(f"split_plus_decode_epochs_per_s: {epochs / total_s:.0f}")
    convbin = shutil.which("convbin")
    if convbin is None:
        print("convbin_s: unavailable")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "bench.rt17"
        src.write_bytes(stream)
        cmd = [
            convbin,
            "-r",
            "rt17",
            "-o",
            str(Path(tmp) / "o.obs"),
            "-n",
            str(Path(tmp) / "n.nav"),
        ]
        convbin_s = _best_of(
            3, lambda: subprocess.run([*cmd, str(src)], check=True, capture_output=True)
        )
    print(f"convbin_s: {convbin_s:.3f}")
    print(f"convbin_epochs_per_s: {epochs / convbin_s:.0f}")
    print(f"ratio_split_plus_decode_vs_convbin: {convbin_s / total_s:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
