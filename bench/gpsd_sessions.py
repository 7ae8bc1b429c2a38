"""The served fix against the receiver's own on gpsd's 74 recorded sessions (no truth).

gpsd's regression logs (``../shared/testdata/gpsd/``) are short sessions of dozens of
receivers: cold starts, 2-D fixes, few satellites, gaps, bad time tags. They carry no
truth, so this benchmark measures what can be measured without one: how far the served
(filtered) fix lies from the receiver's fix at the same epoch, in metres and in the served
fix's own horizontal sigma, with the default configuration. The baseline is the raw fix
itself (distance 0). A filter may move off the receiver's fix by what its sigma allows;
a served fix tens of metres off, claiming metres, on sessions where the receiver is right,
is the fault the product rule forbids (publishing a wrong fix as good). Epochs withheld
(served without a position while a time jump, or an estimate that rests on one fix, awaits
the next epoch's confirmation) are counted.

Printed per session with a filtered epoch: epochs, filtered, withheld, the RMS and worst
served-to-raw distance (m), the share of filtered epochs beyond 3 sigma, and the tracker's
re-initialisations; then ``name: value`` totals. Run:
``.venv/bin/python bench/gpsd_sessions.py`` (about a minute).
"""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path

import numpy as np
from real_sessions import real_root  # this folder's own module: bench/ is sys.path[0]

from markovgps.core.errors import MarkovGpsError
from markovgps.core.frames import LocalFrame
from markovgps.daemon.commands.replay.session import SessionReplay
from markovgps.daemon.config import DEFAULTS
from markovgps.daemon.tracking.build import filter_from_config
from markovgps.daemon.tracking.session import open_session


def gpsd_root() -> Path:
    """gpsd's sessions beside the real recordings (real_sessions.py finds the folder)."""
    return real_root().parent / "gpsd"


def session_figures(path: Path) -> dict[str, float] | None:
    """The figures of one session (None when it has no filtered epoch)."""
    fix_filter = filter_from_config(DEFAULTS)
    replay = SessionReplay(open_session(str(path)), fix_filter)
    replay.open()
    rows = list(replay.rows())
    frame: LocalFrame | None = None
    dist, norm = [], []
    withheld = 0
    for row in rows:
        if row.raw_lat_deg is None or row.raw_lon_deg is None:
            continue
        if row.lat_deg is None or row.lon_deg is None:
            withheld += 1
            continue
        if not row.filtered or row.sigma_e_m is None or row.sigma_n_m is None:
            continue
        if frame is None:
            frame = LocalFrame(row.raw_lat_deg, row.raw_lon_deg, 0.0)
        e0, n0, _ = frame.enu_of(row.raw_lat_deg, row.raw_lon_deg, 0.0)
        e1, n1, _ = frame.enu_of(row.lat_deg, row.lon_deg, 0.0)
        d = math.hypot(float(e1 - e0), float(n1 - n0))
        dist.append(d)
        norm.append(d / math.hypot(row.sigma_e_m, row.sigma_n_m))
    if not dist:
        return None
    d_arr, n_arr = np.array(dist), np.array(norm)
    return {
        "epochs": float(len(rows)),
        "filtered": float(len(dist)),
        "withheld": float(withheld),
        "rms_m": float(np.sqrt(np.mean(d_arr**2))),
        "worst_m": float(d_arr.max()),
        "beyond_3_sigma": float(np.mean(n_arr > 3.0)),
        "reinits": float(fix_filter.counters.reinits),
    }


def main() -> int:
    logging.basicConfig(level=logging.ERROR)
    root = gpsd_root()
    logs = sorted(root.glob("*/*.log"))
    if not logs:
        print(f"no gpsd sessions under {root} (set MARKOVGPS_TESTDATA)", file=sys.stderr)
        return 1
    print(f"testdata: {root}")
    print("| session | epochs | filtered | withheld | rms m | worst m | > 3 sigma | reinits |")
    print("|---|---|---|---|---|---|---|---|")
    totals: list[dict[str, float]] = []
    for path in logs:
        if sys.stderr.isatty():
            print(f"\r{path.name:40s}", end="", file=sys.stderr, flush=True)
        try:
            fig = session_figures(path)
        except MarkovGpsError as exc:
            print(f"| {path.name} | not replayed: {exc} |")
            continue
        if fig is None:
            continue
        totals.append(fig)
        print(
            f"| {path.name} | {fig['epochs']:.0f} | {fig['filtered']:.0f} | "
            f"{fig['withheld']:.0f} | {fig['rms_m']:.2f} | {fig['worst_m']:.2f} | "
            f"{fig['beyond_3_sigma']:.3f} | {fig['reinits']:.0f} |"
        )
    if sys.stderr.isatty():
        print("\r" + " " * 40 + "\r", end="", file=sys.stderr)
    filtered = sum(f["filtered"] for f in totals)
    beyond = sum(f["beyond_3_sigma"] * f["filtered"] for f in totals)
    print(f"sessions_filtered: {len(totals)}")
    print(f"epochs_filtered: {filtered:.0f}")
    print(f"epochs_withheld: {sum(f['withheld'] for f in totals):.0f}")
    print(f"share_beyond_3_sigma_of_raw: {beyond / filtered:.4f}")
    print(f"sessions_worst_over_10_m: {sum(f['worst_m'] > 10.0 for f in totals)}")
    print(f"worst_m: {max(f['worst_m'] for f in totals):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
