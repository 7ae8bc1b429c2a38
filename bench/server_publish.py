"""What serving one fix costs in markovgps's gpsd-protocol server, against peers in the same run.

Prints ``name: value`` lines:

* ``dumps_us_per_tpv`` / ``json_dumps_us_per_tpv`` / ``dumps_ratio_vs_json``: our gpsd-format
  encoder (fixed float formats, member order, dropping absent members) against the standard
  library's compact ``json.dumps`` of the same TPV (shortest floats, no reordering);
* ``tpv_object_dop_us``: building a receiver TPV (gpsd's DOP x UERE error model);
* ``tpv_object_filter_us``: building the smoothed TPV from a covariance (95 % circle and sphere);
  ``circle_radius_us`` and ``sphere_radius_us`` are its two radius solutions;
* ``publish_us_per_tpv_100_clients``: one ``publish_tpv`` to 100 JSON watchers on loopback
  (encode once, policy check, non-blocking write per client), against
  ``bare_write_us_per_tpv_100_clients``: writing the same pre-encoded line to the same 100
  transports in a plain loop; ``publish_ratio_vs_bare_write``.

Run: ``.venv/bin/python bench/server_publish.py``.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Callable

from markovgps.core.confidence import circle_radius_m, sphere_radius_m
from markovgps.daemon.service import gpsd_json
from markovgps.daemon.service.server import GpsdServer
from markovgps.drivers.epoch import Dops, Epoch, FixMode, FixStatus

EPOCH = Epoch(
    device="/dev/ttyUSB0", time_s=1.7e9, mode=FixMode.FIX_3D, status=FixStatus.DGPS,
    lat_deg=44.0688674, lon_deg=-121.3141093, alt_hae_m=1117.061, alt_msl_m=1139.2155,
    geoid_sep_m=-22.154, speed_mps=0.01, track_deg=14.4, vel_enu_mps=(0.01, 0.0, -0.05),
    dops=Dops(hdop=0.9, vdop=1.3, pdop=1.6),
)  # fmt: skip
UNCERTAINTY = gpsd_json.FixUncertainty(sigma_e_m=0.8, sigma_n_m=1.1, sigma_u_m=2.0, cov_en_m2=0.2)


def per_call_us(fn: Callable[[], object], repeat: int) -> float:
    """Best of three runs of ``repeat`` calls, in microseconds per call."""
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(repeat):
            fn()
        best = min(best, time.perf_counter() - start)
    return best / repeat * 1e6


async def publish_costs(clients: int, tpvs: int) -> tuple[float, float]:
    server = GpsdServer()
    port = await server.listen_tcp("127.0.0.1", 0)
    readers = []
    for _ in range(clients):
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        writer.write(b'?WATCH={"enable":true,"json":true}\n')
        readers.append((reader, writer))
    while server.json_watcher_count < clients:
        await asyncio.sleep(0.01)

    async def drain(reader: asyncio.StreamReader) -> None:
        while await reader.read(1 << 16):
            pass

    drains = [asyncio.ensure_future(drain(r)) for r, _ in readers]
    tpv = gpsd_json.tpv_object(EPOCH)
    line = gpsd_json.encode_line(tpv)
    transports = [c.transport for c in list(server._clients) if c.transport is not None]
    publish_s = bare_s = 0.0
    for _ in range(tpvs):
        start = time.perf_counter()
        server.publish_tpv(tpv)
        publish_s += time.perf_counter() - start
        await asyncio.sleep(0.001)  # let the clients read
        start = time.perf_counter()
        for transport in transports:
            transport.write(line)
        bare_s += time.perf_counter() - start
        await asyncio.sleep(0.001)
    for _, writer in readers:
        writer.close()
    await server.close()
    for task in drains:
        task.cancel()
    return publish_s / tpvs * 1e6, bare_s / tpvs * 1e6


def main() -> None:
    tpv = gpsd_json.tpv_object(EPOCH)
    ours = per_call_us(lambda: gpsd_json.dumps(tpv), 20_000)
    peer = per_call_us(lambda: json.dumps(tpv, separators=(",", ":")), 20_000)
    print(f"dumps_us_per_tpv: {ours:.2f}")
    print(f"json_dumps_us_per_tpv: {peer:.2f}")
    print(f"dumps_ratio_vs_json: {ours / peer:.2f}")
    print(f"tpv_object_dop_us: {per_call_us(lambda: gpsd_json.tpv_object(EPOCH), 20_000):.2f}")
    filtered = per_call_us(lambda: gpsd_json.tpv_object(EPOCH, uncertainty=UNCERTAINTY), 300)
    print(f"tpv_object_filter_us: {filtered:.1f}")
    major, minor = UNCERTAINTY.horizontal_principal_variances_m2()
    print(f"circle_radius_us: {per_call_us(lambda: circle_radius_m(major, minor), 300):.1f}")
    sphere = per_call_us(lambda: sphere_radius_m((major, minor, 4.0)), 300)
    print(f"sphere_radius_us: {sphere:.1f}")
    publish_us, bare_us = asyncio.run(publish_costs(100, 300))
    print(f"publish_us_per_tpv_100_clients: {publish_us:.1f}")
    print(f"bare_write_us_per_tpv_100_clients: {bare_us:.1f}")
    print(f"publish_ratio_vs_bare_write: {publish_us / bare_us:.2f}")


if __name__ == "__main__":
    main()
