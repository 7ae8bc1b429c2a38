"""Our single-point positions from Trimble RT17 files against RTKLIB's ``rnx2rtkp -p 0``.

For each file: ``convbin -r rt17 -tr DATE 00:00:00 FILE -o X.obs -n X.nav`` (in a temporary
folder), then ``rnx2rtkp -p 0 -u`` with GPS only, a 15-degree mask, the broadcast
ionosphere and Saastamoinen (``pos1-navsys=1``, ``pos1-elmask=15``, ``pos1-ionoopt=brdc``,
``pos1-tropopt=saas``; RTKLIB 2.4.3 reads ``key=value`` without a space after ``=``).
Ours runs in this process on the RT17 file itself, two ways:

* ``stream``: :class:`~markovgps.drivers.decoder.StreamDecoder` as the daemon runs it:
  ephemerides are known from the moment they arrive in the stream, so the first epochs
  of a file (before four ephemerides have come) are not solved;
* ``file``: the file's ephemerides and ION first, then every measurement epoch (what
  rnx2rtkp does with a navigation file): the like-for-like comparison.

The L1/L2 ionosphere-free option is compared with rnx2rtkp's (``pos1-ionoopt=dual-freq``,
``pos1-frequency=l1+l2``) the same way, with the file's ephemerides first.

Epochs are matched by their UTC time (ours: the receive time corrected by the solved
clock bias, as rnx2rtkp's). Printed per file (``name: value``): epochs solved by each,
median/p95/max 3-D difference (m), RAIM exclusions, for the static files with L1 Doppler
the RMS of our 3-D Doppler speed (m/s), wall times (ours: reading, decoding and
solving in this process; rnx2rtkp: its process, reading the RINEX included; convbin is
not counted; the fastest of ``--repeats`` runs each, since the machine is shared), the CPU
times likewise (ours: this process; rnx2rtkp: the child's user + system time), less
disturbed by other load than wall time, and the per-epoch cost.

Run: ``.venv/bin/python bench/spp_vs_rtklib.py [--data DIR] [--all]`` (``--all`` adds the
2014-07-05 files, whose receiver clock is wrong: documented, not a target).
"""

from __future__ import annotations

import argparse
import calendar
import contextlib
import math
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from markovgps.core.errors import PositioningError
from markovgps.core.frames import geodetic_to_ecef_scalar
from markovgps.core.gnss.spp import SppOptions
from markovgps.core.gnss.types import GpsEphemeris, IonUtc
from markovgps.drivers.decoder import Report, StreamDecoder
from markovgps.drivers.positioning import ComputedFix, Positioner
from markovgps.drivers.trimble_records import RawMeasurementEpoch

RTKLIB_OPTIONS = "pos1-navsys=1\npos1-elmask=15\npos1-ionoopt=brdc\npos1-tropopt=saas\n"
# the L1/L2 ionosphere-free option against RTKLIB's (C1 + P2, no TGD, no ionosphere model)
RTKLIB_IONO_FREE_OPTIONS = RTKLIB_OPTIONS.replace("brdc", "dual-freq") + "pos1-frequency=l1+l2\n"
TARGET_FILES = ("c", "e", "ce", "ee")
DOPPLER_FILES = ("ce", "ee")


@dataclass(frozen=True, slots=True)
class RtklibRun:
    """rnx2rtkp's solutions by UTC time (POSIX s, to 0.1 s) -> ECEF (m), and its wall time."""

    solutions: dict[float, tuple[float, float, float]]
    wall_s: float
    epochs_in: int
    cpu_s: float


@dataclass(frozen=True, slots=True)
class OursRun:
    """Our fixes by UTC time (0.1 s), the wall time, the epochs offered and the counters."""

    fixes: dict[float, ComputedFix]
    wall_s: float
    epochs_in: int
    counters: dict[str, int]
    cpu_s: float


@dataclass(frozen=True, slots=True)
class Comparison:
    """3-D differences (m) over the epochs both solved."""

    matched: int
    median_m: float
    p95_m: float
    max_m: float


def data_dir() -> Path:
    """The RT17 test files: MARKOVGPS_TESTDATA's gpsd/ sibling or child real/, else ../shared."""
    root = Path(os.environ.get("MARKOVGPS_TESTDATA", Path(__file__).resolve().parents[1].parent))
    for candidate in (
        root / "real" / "trimble-rt17",
        root.parent / "real" / "trimble-rt17",
        root / "shared" / "testdata" / "real" / "trimble-rt17",
    ):
        if candidate.is_dir():
            return candidate
    return root / "real" / "trimble-rt17"


def run_rtklib(
    rt17: Path, day: str, workdir: Path, repeats: int = 1, options: str = RTKLIB_OPTIONS
) -> RtklibRun:
    """convbin then rnx2rtkp -p 0 on ``rt17`` (``day`` as yyyy/mm/dd); rnx2rtkp is timed
    (the fastest of ``repeats`` runs)."""
    obs, nav, pos = workdir / "x.obs", workdir / "x.nav", workdir / "x.pos"
    conf = workdir / "opts.conf"
    conf.write_text(options)
    subprocess.run(
        ["convbin", "-r", "rt17", "-tr", day, "00:00:00", str(rt17), "-o", str(obs), "-n",
         str(nav)],
        check=True, capture_output=True,
    )  # fmt: skip
    wall_s = cpu_s = math.inf
    for _ in range(repeats):
        cpu0 = _children_cpu_s()
        start = time.perf_counter()
        subprocess.run(
            ["rnx2rtkp", "-p", "0", "-u", "-k", str(conf), "-o", str(pos), str(obs), str(nav)],
            check=True, capture_output=True,
        )  # fmt: skip
        wall_s = min(wall_s, time.perf_counter() - start)
        cpu_s = min(cpu_s, _children_cpu_s() - cpu0)
    epochs_in = sum(1 for line in obs.read_text().splitlines() if line.startswith(">"))
    return RtklibRun(parse_pos(pos.read_text()), wall_s, epochs_in, cpu_s)


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def parse_pos(text: str) -> dict[float, tuple[float, float, float]]:
    """An RTKLIB ``.pos`` (lat/lon/height, UTC time with ``-u``) as time key -> ECEF (m)."""
    out: dict[float, tuple[float, float, float]] = {}
    for line in text.splitlines():
        if line.startswith("%") or not line.strip():
            continue
        fields = line.split()
        ymd, hms = fields[0], fields[1]
        y, mo, d = (int(v) for v in ymd.split("/"))
        hh, mm, ss = hms.split(":")
        t = calendar.timegm((y, mo, d, int(hh), int(mm), 0)) + float(ss)
        lat, lon, h = float(fields[2]), float(fields[3]), float(fields[4])
        out[time_key(t)] = geodetic_to_ecef_scalar(lat, lon, h)
    return out


def time_key(posix_s: float) -> float:
    """Epoch-matching key: the time rounded to 0.1 s (both sides' times are the receive
    time minus the solved clock bias, which differ by microseconds)."""
    return round(posix_s, 1)


def run_ours(rt17: Path, *, ephemerides_first: bool, options: SppOptions | None = None) -> OursRun:
    """Our fixes of ``rt17``: as the daemon decodes the stream, or with the file's
    ephemerides and ION loaded before the first epoch (see the module)."""
    start = time.perf_counter()
    cpu0 = time.process_time()
    reports = _decoded(rt17)
    # the positioner the decoder runs with spp="on", fed in the same order, so that the
    # core solutions (not only the Epochs) are at hand
    positioner = Positioner(str(rt17), protocol="rt17-spp", options=options)
    if ephemerides_first:
        for r in reports:
            if isinstance(r, GpsEphemeris | IonUtc):
                positioner.feed(r)
    fixes: dict[float, ComputedFix] = {}
    epochs_in = 0
    for r in reports:
        if isinstance(r, RawMeasurementEpoch):
            epochs_in += 1
        elif ephemerides_first:
            continue
        fix = positioner.feed(r)
        if fix is not None:
            fixes[_key(fix)] = fix
    wall_s = time.perf_counter() - start
    cpu_s = time.process_time() - cpu0
    return OursRun(fixes, wall_s, epochs_in, dict(positioner.counters), cpu_s)


def _decoded(rt17: Path) -> list[Report]:
    """Every report of the RT17 file (a plain capture: its bytes, no receive times)."""
    decoder = StreamDecoder(str(rt17), spp="off")
    return [*decoder.feed(rt17.read_bytes()), *decoder.flush()]


def _key(fix: ComputedFix) -> float:
    assert fix.epoch.time_s is not None
    return time_key(fix.epoch.time_s)


def compare(ours: OursRun, rtklib: RtklibRun) -> Comparison:
    """3-D distances between the two solutions at the epochs both solved."""
    common = sorted(set(ours.fixes) & set(rtklib.solutions))
    if not common:
        return Comparison(0, math.nan, math.nan, math.nan)
    diffs = np.array(
        [math.dist(ours.fixes[k].solution.position_ecef_m, rtklib.solutions[k]) for k in common]
    )
    return Comparison(
        len(common),
        float(np.median(diffs)),
        float(np.percentile(diffs, 95)),
        float(diffs.max()),
    )


def speed_rms_mps(ours: OursRun) -> float | None:
    """RMS of the 3-D Doppler speed over our fixes with a velocity (m/s)."""
    speeds = [
        math.hypot(*f.solution.velocity_ecef_mps)
        for f in ours.fixes.values()
        if f.solution.velocity_ecef_mps is not None
    ]
    if not speeds:
        return None
    return math.sqrt(statistics.fmean(s * s for s in speeds))


def bench_file(name: str, rt17: Path, day: str, repeats: int) -> None:
    """Print the comparison of one file (wall times: the fastest of ``repeats`` runs)."""
    with tempfile.TemporaryDirectory(prefix="spp-bench-") as tmp:
        rtk = run_rtklib(rt17, day, Path(tmp), repeats)
    stream = run_ours(rt17, ephemerides_first=False)
    runs = [run_ours(rt17, ephemerides_first=True) for _ in range(repeats)]
    loaded = min(runs, key=lambda r: r.wall_s)
    print(f"{name}.epochs_in: {rtk.epochs_in}")
    print(f"{name}.rnx2rtkp_solved: {len(rtk.solutions)}")
    for label, ours in (("file", loaded), ("stream", stream)):
        cmp = compare(ours, rtk)
        print(f"{name}.{label}.ours_solved: {len(ours.fixes)}")
        solved_ratio = len(ours.fixes) / max(len(rtk.solutions), 1)
        print(f"{name}.{label}.solved_ratio_vs_rnx2rtkp: {solved_ratio:.3f}")
        print(f"{name}.{label}.matched: {cmp.matched}")
        print(f"{name}.{label}.diff3d_median_m: {cmp.median_m:.4f}")
        print(f"{name}.{label}.diff3d_p95_m: {cmp.p95_m:.4f}")
        print(f"{name}.{label}.diff3d_max_m: {cmp.max_m:.4f}")
        print(f"{name}.{label}.raim_exclusions: {ours.counters.get('raim_exclusions', 0)}")
        print(f"{name}.{label}.counters: {ours.counters}")
    rms = speed_rms_mps(loaded)
    if rms is not None:
        print(f"{name}.file.doppler_speed_rms_mps: {rms:.4f}")
    with tempfile.TemporaryDirectory(prefix="spp-bench-") as tmp:
        rtk_if = run_rtklib(rt17, day, Path(tmp), options=RTKLIB_IONO_FREE_OPTIONS)
    ours_if = run_ours(rt17, ephemerides_first=True, options=SppOptions(ionosphere_free=True))
    cmp_if = compare(ours_if, rtk_if)
    print(f"{name}.iono_free.solved_ours_rnx2rtkp: {len(ours_if.fixes)} {len(rtk_if.solutions)}")
    print(f"{name}.iono_free.diff3d_median_m: {cmp_if.median_m:.4f}")
    print(f"{name}.iono_free.diff3d_p95_m: {cmp_if.p95_m:.4f}")
    print(f"{name}.wall_ours_s: {loaded.wall_s:.4f}")
    print(f"{name}.wall_rnx2rtkp_s: {rtk.wall_s:.4f}")
    print(f"{name}.wall_ratio_ours_over_rnx2rtkp: {loaded.wall_s / rtk.wall_s:.2f}")
    fastest_cpu_s = min(r.cpu_s for r in runs)
    print(f"{name}.cpu_ours_s: {fastest_cpu_s:.4f}")
    print(f"{name}.cpu_rnx2rtkp_s: {rtk.cpu_s:.4f}")
    print(f"{name}.cpu_ratio_ours_over_rnx2rtkp: {fastest_cpu_s / max(rtk.cpu_s, 1e-6):.2f}")
    ours_per_epoch = loaded.wall_s / max(len(loaded.fixes), 1)
    rtk_per_epoch = rtk.wall_s / max(len(rtk.solutions), 1)
    print(f"{name}.per_epoch_ours_ms: {1e3 * ours_per_epoch:.3f}")
    print(f"{name}.per_epoch_rnx2rtkp_ms: {1e3 * rtk_per_epoch:.3f}")
    print(f"{name}.per_epoch_ratio: {ours_per_epoch / rtk_per_epoch:.2f}")
    solve_s = _solve_only_s(rt17)
    print(f"{name}.solve_only_per_epoch_ms: {1e3 * solve_s / max(len(loaded.fixes), 1):.3f}")


def _solve_only_s(rt17: Path) -> float:
    """Wall time of solving the file's epochs alone (decoding done before the clock)."""
    reports = _decoded(rt17)
    positioner = Positioner(str(rt17))
    for r in reports:
        if isinstance(r, GpsEphemeris | IonUtc):
            positioner.feed(r)
    raw = [positioner.observation_epoch(r) for r in reports if isinstance(r, RawMeasurementEpoch)]
    start = time.perf_counter()
    for obs in raw:
        with contextlib.suppress(PositioningError):
            positioner.position(obs)
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None, help="folder of the rt17 files")
    parser.add_argument("--all", action="store_true", help="also the 2014-07-05 files")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs, the fastest kept")
    args = parser.parse_args(argv)
    if shutil.which("convbin") is None or shutil.which("rnx2rtkp") is None:
        print("convbin/rnx2rtkp not installed (Debian package rtklib)", file=sys.stderr)
        return 1
    folder = args.data if args.data is not None else data_dir()
    days = [("20140706", "2014/07/06")] + ([("20140705", "2014/07/05")] if args.all else [])
    for stamp, day in days:
        for kind in TARGET_FILES:
            rt17 = folder / f"rt17{kind}_{stamp}.rt17"
            bench_file(f"rt17{kind}_{stamp}", rt17, day, args.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
