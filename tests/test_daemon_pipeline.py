"""The pipeline's two ways of reading a source: the event loop on a descriptor, or the thread.

A serial receiver (a real pty) is read by the event loop itself while it is connected; when
it is unplugged the loop stops watching its descriptor and the reader thread takes over (it
is the one that waits out the back-off and reopens). A source without a descriptor goes
through the reader thread.
"""

from __future__ import annotations

import asyncio
import os
import time
import tty
from collections.abc import Callable, Mapping
from pathlib import Path

import pytest
from conftest import REPO_ROOT

from markovgps.daemon.config import Overrides, load_daemon_config
from markovgps.daemon.service.pipeline import Pipeline
from markovgps.daemon.service.server import GpsdServer
from markovgps.daemon.tracking.build import filter_from_config
from markovgps.daemon.tracking.fix_filter import FixFilter
from markovgps.drivers.nmea_out import gga_sentence, gst_sentence, rmc_sentence
from markovgps.drivers.sources import Backoff, open_source
from markovgps.drivers.sources.base import ByteSource, Chunk

DEADLINE_S = 10.0


class RecordingServer(GpsdServer):
    """A server without listeners that keeps the TPVs and device changes it is given."""

    def __init__(self) -> None:
        super().__init__()
        self.tpvs: list[Mapping[str, object]] = []
        self.activations: list[bool] = []
        self.announced: list[Mapping[str, object]] = []

    def publish_tpv(self, tpv: Mapping[str, object]) -> None:
        self.tpvs.append(tpv)
        super().publish_tpv(tpv)

    def device_changed(self, device: Mapping[str, object], *, activated: bool) -> None:
        self.activations.append(activated)
        self.announced.append(device)
        super().device_changed(device, activated=activated)


def _epoch(time_s: float) -> bytes:
    lat, lon = 52.5163, 13.3777
    return (
        gga_sentence(time_s=time_s, lat_deg=lat, lon_deg=lon, quality=1, alt_msl_m=34.0,
                     geoid_sep_m=39.5, satellites_used=10, hdop=0.9)
        + rmc_sentence(time_s=time_s, valid=True, lat_deg=lat, lon_deg=lon, speed_mps=0.0,
                       track_deg=0.0)
        + gst_sentence(time_s=time_s, rms_m=1.0, major_m=0.9, minor_m=0.7, orient_deg=30.0,
                       sigma_lat_m=0.8, sigma_lon_m=0.7, sigma_alt_m=1.5)
    )  # fmt: skip


async def _until(condition: Callable[[], bool], what: str) -> None:
    end_s = time.monotonic() + DEADLINE_S
    while not condition():
        assert time.monotonic() < end_s, f"timed out waiting for {what}"
        await asyncio.sleep(0.02)


def _filter() -> FixFilter:
    return filter_from_config(
        load_daemon_config(REPO_ROOT / "config" / "markovgps.toml", Overrides())
    )


def test_a_serial_source_is_read_by_the_event_loop_until_it_is_unplugged() -> None:
    async def scenario() -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        server = RecordingServer()

        def on_state(active: bool, path: str) -> None:  # as the service forwards it
            pipeline.on_source_state(active, path)

        source = open_source(
            f"serial:{os.ttyname(slave)}?baud=38400", backoff=Backoff(0.05), on_state=on_state
        )
        pipeline = Pipeline(source, server, _filter())
        pipeline.start()
        try:
            await _until(lambda: pipeline.loop_fd is not None, "the loop to watch the fd")
            assert pipeline.loop_fd == source.fileno()
            start_s = float(int(time.time()))
            for k in range(5):
                os.write(master, _epoch(start_s + 0.1 * k))
                await asyncio.sleep(0.03)
            await _until(lambda: len(server.tpvs) >= 4, "TPVs")
            assert pipeline.counters.thread_items == 0  # every chunk came through the loop
            assert pipeline.counters.loop_items >= 5
            device = server.announced[0]  # the tty's line, as gpsd reports a serial device
            assert (device["driver"], device["native"], device["bps"], device["parity"],
                    device["stopbits"]) == ("NMEA0183", 0, 38400, "N", 1)  # fmt: skip
            assert pipeline.active and pipeline.reader_alive
            os.close(master)  # unplug: the tty reads as gone
            await _until(lambda: not pipeline.active, "the device to be reported lost")
            await _until(lambda: pipeline.loop_fd is None, "the loop to give the fd back")
            assert server.activations == [True, False]
            assert server.tpvs[-1]["mode"] == 1  # clients are told there is no fix
            assert pipeline.reader_alive  # the thread now waits out the back-off
        finally:
            t0 = time.monotonic()
            await pipeline.stop()
            assert time.monotonic() - t0 < 2.5
            os.close(slave)
        assert not pipeline.reader_alive

    asyncio.run(asyncio.wait_for(scenario(), 30.0))


class _ChunksWithoutFd(ByteSource):
    """A byte source with no descriptor: chunks on demand, then silence."""

    def __init__(self, chunks: list[bytes]) -> None:
        self.chunks = list(chunks)

    @property
    def path(self) -> str:
        return "test:nofd"

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    def read(self, timeout_s: float) -> Chunk | None:
        if not self.chunks:
            time.sleep(min(timeout_s, 0.05))
            return None
        return Chunk(self.chunks.pop(0), time.time())


def test_a_source_without_a_descriptor_is_read_by_the_thread() -> None:
    async def scenario() -> None:
        start_s = float(int(time.time()))
        source = _ChunksWithoutFd([_epoch(start_s + 0.1 * k) for k in range(5)])
        server = RecordingServer()
        pipeline = Pipeline(source, server, _filter())
        pipeline.start()
        try:
            await _until(lambda: len(server.tpvs) >= 4, "TPVs")
            assert pipeline.loop_fd is None
            assert pipeline.counters.chunks == 5 == pipeline.counters.thread_items
        finally:
            await pipeline.stop()

    asyncio.run(asyncio.wait_for(scenario(), 30.0))


def test_a_replay_is_announced_as_gpsfakes_pty_with_the_driver_once_identified(
    gpsd_testdata: Path,
) -> None:
    # gpsd announces a DEVICE again when it identifies the driver; behind gpsfake's pty
    # (4800 8N1) a binary receiver is native 1. Strict clients need every one of the members.
    log = gpsd_testdata / "trimble" / "trimble-lassen_iq.log"

    async def scenario() -> list[Mapping[str, object]]:
        server = RecordingServer()
        pipeline = Pipeline(open_source(f"replay:{log}?speed=inf"), server, _filter())
        pipeline.start()
        try:
            await _until(lambda: len(server.announced) >= 2, "the driver's DEVICE")
        finally:
            await pipeline.stop()
        return server.announced

    first, identified, *_ = asyncio.run(asyncio.wait_for(scenario(), 30.0))
    assert first["driver"] == "NMEA0183" and first["native"] == 0
    assert identified["driver"] == "Trimble TSIP"
    members = {k: identified[k] for k in ("native", "bps", "parity", "stopbits", "cycle")}
    assert members == {"native": 1, "bps": 4800, "parity": "N", "stopbits": 1, "cycle": 1.0}
    assert identified["activated"] == first["activated"]
    assert isinstance(identified["subtype"], str) and identified["mincycle"] == 1.0


@pytest.mark.parametrize("uri", ["tcp://127.0.0.1:9", "sim:?seed=1"])
def test_only_serial_lines_and_ptys_have_line_settings(uri: str) -> None:
    line = open_source(uri).serial_line
    assert (line is None) == uri.startswith("tcp:")
