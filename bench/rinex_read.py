"""Read speed of the RINEX observation reader (epochs per second), against its peers.

A seeded synthetic RINEX 3.04 file, 24 h at 1 Hz (86,400 epochs) of ``--sats`` GPS
satellites (default 10) with the eight GPS codes of a modern receiver (C1C L1C D1C S1C C2W
L2W D2W S2W), is written to a temporary directory, plain and gzipped. Measured in the same
run, medians over ``--rounds`` rounds, printed as ``name: value`` lines:

* ``lines_only_s``: iterating the plain file's text lines and nothing else (the I/O floor);
* ``obs_plain_s`` / ``obs_plain_epochs_per_s``: :meth:`ObsReader.epochs` over the plain file;
* ``obs_gzip_s``: the same over the gzipped file;
* ``raw_plain_s``: :meth:`ObsReader.raw_epochs` (every code with LLI/SSI) over the plain file;
* ``convbin_s``: RTKLIB's ``convbin -r rinex`` converting the plain file to RINEX 3.04 (a C
  reader plus writer; skipped when convbin is not installed);
* ratios: ``obs_vs_lines``, ``obs_vs_convbin``;
* the real files of ``../shared/testdata/real/`` (or beside ``$MARKOVGPS_TESTDATA``),
  ``geonet-rinex`` and ``nagoya-static-rinex``: epochs, GPS records, other systems' records,
  malformed, ephemerides and skipped navigation records, and read times.
"""

from __future__ import annotations

import argparse
import gzip
import os
import random
import shutil
import statistics
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from markovgps.drivers.rinex.nav import read_nav
from markovgps.drivers.rinex.obs import ObsReader

CODES = ("C1C", "L1C", "D1C", "S1C", "C2W", "L2W", "D2W", "S2W")
L1_WAVELENGTH_M = 0.190293672798
L2_WAVELENGTH_M = 0.244210213425
EPOCHS_24H = 86_400
REPO_ROOT = Path(__file__).resolve().parents[1]


def real_testdata() -> Path:
    """``real/`` beside ``MARKOVGPS_TESTDATA``'s ``gpsd/`` (or inside it), else the default."""
    override = os.environ.get("MARKOVGPS_TESTDATA")
    if override:
        root = Path(override)
        return root / "real" if (root / "real").is_dir() else root.parent / "real"
    return REPO_ROOT.parent / "shared" / "testdata" / "real"


def synthesise(path: Path, sats: int, epochs: int, seed: int) -> None:
    """A RINEX 3.04 GPS observation file: ``epochs`` 1 Hz epochs of ``sats`` satellites."""
    rng = random.Random(seed)
    prns = sorted(rng.sample(range(1, 33), sats))
    range0 = {prn: rng.uniform(20e6, 25e6) for prn in prns}
    rate = {prn: rng.uniform(-800.0, 800.0) for prn in prns}
    header = [
        f"{'3.04':>9}{'':11}{'OBSERVATION DATA':20}{'G':20}RINEX VERSION / TYPE",
        f"{'markovgps bench':60}PGM / RUN BY / DATE",
        f"{'BNCH':60}MARKER NAME",
        f"{-3817680.9841:14.4f}{3562840.0688:14.4f}{3650158.4543:14.4f}{'':18}APPROX POSITION XYZ",
        f"{f'G{len(CODES):5d} ' + ' '.join(CODES):60}SYS / # / OBS TYPES",
        f"{1.0:10.3f}{'':50}INTERVAL",
        f"{2024:6d}{1:6d}{1:6d}{0:6d}{0:6d}{0.0:13.7f}{'':5}GPS{'':9}TIME OF FIRST OBS",
        f"{'':60}END OF HEADER",
    ]
    with path.open("w") as f:
        f.write("\n".join(header) + "\n")
        for k in range(epochs):
            h, rem = divmod(k, 3600)
            mi, s = divmod(rem, 60)
            f.write(f"> 2024 01 01 {h:02d} {mi:02d} {s:10.7f}  0{sats:3d}\n")
            for prn in prns:
                rho = range0[prn] + rate[prn] * k + rng.gauss(0.0, 0.5)
                dop = -rate[prn] / L1_WAVELENGTH_M
                l1 = (rho, rho / L1_WAVELENGTH_M, dop, 45.0 + rng.random())
                l2 = (rho + 3.0, rho / L2_WAVELENGTH_M, dop * 0.779, 40.0 + rng.random())
                values = l1 + l2
                f.write(f"G{prn:02d}" + "".join(f"{v:14.3f}  " for v in values).rstrip() + "\n")


def timed(work: Callable[[], object]) -> float:
    start = time.perf_counter()
    work()
    return time.perf_counter() - start


def count_epochs(path: Path) -> int:
    with ObsReader(path) as reader:
        return sum(1 for _ in reader.epochs())


def count_raw(path: Path) -> int:
    with ObsReader(path) as reader:
        return sum(1 for _ in reader.raw_epochs())


def lines_only(path: Path) -> int:
    with path.open(encoding="latin-1") as f:
        return sum(1 for _ in f)


def convbin(path: Path, out: Path) -> None:
    subprocess.run(["convbin", "-r", "rinex", "-v", "3.04", "-o", str(out), str(path)],
                   check=True, capture_output=True, timeout=600)  # fmt: skip


def real_files() -> None:
    geonet, nagoya = real_testdata() / "geonet-rinex", real_testdata() / "nagoya-static-rinex"
    pairs = [
        ("geonet_0759", geonet / "07590920.05o", geonet / "07590920.05n"),
        ("geonet_3040", geonet / "30400920.05o", geonet / "30400920.05n"),
        ("nagoya", nagoya / "rover.obs.gz", nagoya / "base.nav"),
    ]
    for name, obs, nav in pairs:
        if not obs.exists():
            print(f"{name}: missing ({obs})")
            continue
        start = time.perf_counter()
        with ObsReader(obs) as reader:
            n = sum(1 for _ in reader.epochs())
            counts = reader.counts
        obs_s = time.perf_counter() - start
        start = time.perf_counter()
        data = read_nav(nav)
        nav_s = time.perf_counter() - start
        others = ",".join(f"{k}={v}" for k, v in sorted(counts.other_systems.items())) or "none"
        print(f"{name}_epochs: {n}")
        print(f"{name}_gps_records: {counts.gps_records}")
        print(f"{name}_other_system_records: {others}")
        print(f"{name}_malformed: {counts.malformed_lines + counts.malformed_records}")
        print(f"{name}_event_records: {counts.event_records}")
        print(f"{name}_obs_read_s: {obs_s:.4f}")
        print(f"{name}_gps_ephemerides: {len(data.ephemerides)}")
        print(f"{name}_gps_prns: {len({e.prn for e in data.ephemerides})}")
        skipped = ",".join(f"{k}={v}" for k, v in sorted(data.skipped.items())) or "none"
        print(f"{name}_nav_skipped: {skipped}")
        print(f"{name}_nav_read_s: {nav_s:.4f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sats", type=int, default=10)
    parser.add_argument("--epochs", type=int, default=EPOCHS_24H)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        plain = Path(tmp) / "bnch0010.24o"
        synthesise(plain, args.sats, args.epochs, args.seed)
        packed = Path(tmp) / "bnch0010.24o.gz"
        with plain.open("rb") as src, gzip.open(packed, "wb", compresslevel=6) as dst:
            shutil.copyfileobj(src, dst)
        print(f"file_mb: {plain.stat().st_size / 1e6:.1f}")
        print(f"gzip_mb: {packed.stat().st_size / 1e6:.1f}")
        have_convbin = shutil.which("convbin") is not None
        out = Path(tmp) / "convbin.obs"
        times: dict[str, list[float]] = {}
        epochs = count_epochs(plain)
        assert epochs == args.epochs, (epochs, args.epochs)
        for _ in range(args.rounds):
            times.setdefault("lines_only_s", []).append(timed(lambda: lines_only(plain)))
            times.setdefault("obs_plain_s", []).append(timed(lambda: count_epochs(plain)))
            times.setdefault("obs_gzip_s", []).append(timed(lambda: count_epochs(packed)))
            times.setdefault("raw_plain_s", []).append(timed(lambda: count_raw(plain)))
            if have_convbin:
                times.setdefault("convbin_s", []).append(timed(lambda: convbin(plain, out)))
        med = {k: statistics.median(v) for k, v in times.items()}
        print(f"epochs: {epochs}")
        for key, value in med.items():
            print(f"{key}: {value:.3f}")
        print(f"obs_plain_epochs_per_s: {epochs / med['obs_plain_s']:.0f}")
        print(f"obs_gzip_epochs_per_s: {epochs / med['obs_gzip_s']:.0f}")
        print(f"obs_vs_lines: {med['obs_plain_s'] / med['lines_only_s']:.1f}")
        if have_convbin:
            print(f"obs_vs_convbin: {med['obs_plain_s'] / med['convbin_s']:.2f}")
        else:
            print("convbin: not installed (no peer ratio)")
    real_files()


if __name__ == "__main__":
    main()
