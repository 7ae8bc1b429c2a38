"""``markovgps watch``: a small gpsd client that prints one line per smoothed fix.

Each line: ISO-8601 UTC time, latitude and longitude in degrees (7 decimals),
height above the ellipsoid, the filter's horizontal and vertical 1-sigma, and
how far the smoothed fix is from the receiver's raw one (from the MARKOVGPS
extension object). When the source is simulated, the true horizontal error of
the raw and of the smoothed fix is shown too. ``--json`` prints the TPV
objects as they arrive instead.

It speaks plain gpsd protocol, so it works against gpsd as well (without the
extension columns).
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import sys
import time
from typing import Any

from markovgps.core.frames import LocalFrame

DEFAULT_TARGET = "127.0.0.1:2948"
WATCH = b'?WATCH={"enable":true,"json":true};\n'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``markovgps watch``."""
    parser.add_argument(
        "target",
        nargs="?",
        default=DEFAULT_TARGET,
        help=f"HOST:PORT or unix:PATH of the daemon (default {DEFAULT_TARGET})",
    )
    parser.add_argument("--json", action="store_true", help="print the TPV objects instead")
    parser.add_argument(
        "--count", type=int, default=0, help="stop after this many fixes (default: never)"
    )
    parser.add_argument(
        "--connect-timeout-s",
        type=float,
        default=30.0,
        help="keep trying to connect this long (default 30)",
    )


def connect(target: str, timeout_s: float) -> socket.socket:
    """A connected stream socket to ``target`` (HOST:PORT or unix:PATH), retrying until timeout."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            if target.startswith("unix:"):
                s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                s.connect(target[5:])
            else:
                host, _, port = target.rpartition(":")
                s = socket.create_connection((host.strip("[]") or "127.0.0.1", int(port)), 5.0)
            s.settimeout(None)
            return s
        except (OSError, ValueError):
            if time.monotonic() >= deadline:
                raise
            time.sleep(0.5)


def _distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    e, n, _ = LocalFrame(lat1, lon1, 0.0).to_enu(lat2, lon2, 0.0)
    return math.hypot(float(e), float(n))


def _same_time(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return a.get("time") is not None and a.get("time") == b.get("time")


def _is_fix(tpv: dict[str, Any]) -> bool:
    """True when the TPV carries a position (``--count`` counts fixes, not no-fix lines)."""
    return tpv.get("lat") is not None and tpv.get("lon") is not None


def format_line(tpv: dict[str, Any], ext: dict[str, Any] | None) -> str:
    """One human line for a TPV and (optionally) its MARKOVGPS object."""
    lat, lon = tpv.get("lat"), tpv.get("lon")
    if lat is None or lon is None:
        return f"{tpv.get('time', '-'):24s} no fix (mode {tpv.get('mode', 0)})"
    alt = tpv.get("altHAE", tpv.get("alt"))
    alt_text = f"{alt:9.2f} m" if alt is not None else "        - m"
    line = f"{tpv.get('time', '-'):24s} {lat:12.7f} {lon:13.7f} {alt_text}"
    if ext is not None and "sigE" in ext:
        sig_h = math.hypot(ext["sigE"], ext["sigN"])
        line += f"  sigma h {sig_h:5.2f} v {ext.get('sigU', math.nan):5.2f} m"
    elif "epx" in tpv and "epy" in tpv:
        line += f"  sigma h {math.hypot(tpv['epx'], tpv['epy']) / 1.96:5.2f} m"
    if ext is not None and "rawLat" in ext:
        line += f"  from raw {_distance_m(ext['rawLat'], ext['rawLon'], lat, lon):6.2f} m"
        if "trueLat" in ext:
            raw_err = _distance_m(ext["trueLat"], ext["trueLon"], ext["rawLat"], ext["rawLon"])
            err = _distance_m(ext["trueLat"], ext["trueLon"], lat, lon)
            line += f"  true error: raw {raw_err:5.2f} m, smoothed {err:5.2f} m"
    return line


def run(args: argparse.Namespace) -> int:
    """Watch until interrupted (or ``--count`` fixes)."""
    print(
        f"markovgps watch: connecting to {args.target} "
        f"(trying for up to {args.connect_timeout_s:g} s)...",
        file=sys.stderr,
        flush=True,
    )
    try:
        sock = connect(args.target, args.connect_timeout_s)
    except (OSError, ValueError) as exc:
        print(f"markovgps watch: cannot connect to {args.target}: {exc}", file=sys.stderr)
        return 1
    printed = 0
    pending: dict[str, Any] | None = None
    with sock, sock.makefile("rb") as stream:
        sock.sendall(WATCH)
        for raw in stream:
            try:
                obj = json.loads(raw)
            except ValueError:
                continue
            cls = obj.get("class")
            if args.json:
                if cls == "TPV":
                    print(json.dumps(obj, separators=(",", ":")), flush=True)
                    printed += _is_fix(obj)
            elif cls == "TPV":
                if pending is not None:
                    print(format_line(pending, None), flush=True)
                    printed += _is_fix(pending)
                pending = obj
            elif cls == "MARKOVGPS" and pending is not None and _same_time(obj, pending):
                print(format_line(pending, obj), flush=True)
                printed += _is_fix(pending)
                pending = None
            if args.count and printed >= args.count:
                return 0
    print("markovgps watch: the daemon closed the connection", file=sys.stderr)
    return 1
