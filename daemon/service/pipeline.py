"""The daemon's one pipeline: source -> decoder -> filter -> server.

A byte source with a file descriptor (serial, TCP) is read by the event loop
itself while it is connected: ``loop.add_reader`` on ``source.fileno()``, one
non-blocking ``read(0)`` per wake-up, so a chunk is decoded, filtered and
published without a hand-off between threads. A reader thread opens the source
and, whenever the source has no descriptor (being reconnected, or one that
never has one: USB, replay, sim, an upstream gpsd), blocks on ``read`` and
hands each item to the event loop through ``call_soon_threadsafe``, at most
:data:`MAX_IN_FLIGHT` at a time. When the loop sees the descriptor go (the
reconnecting source closed it after an unplug) it stops watching it and the
thread takes over again: it waits out the back-off, reopens, and hands the new
descriptor back to the loop. Nothing here waits for a client: the server's
publish calls only queue bytes (each client has a bounded queue; a client that
stops reading is dropped).

Per epoch, in this order (gpsd's order, so clients see the NMEA that caused a
fix before the fix): the receiver's sentences to NMEA watchers, the TPV with
the smoothed fix, the GST with the filter's 1-sigma figures, the MARKOVGPS
extension object, and smoothed NMEA to the plain-NMEA listener. SKY objects
are passed on as the receiver's satellite sentences complete them.

A replayed or simulated source is marked TPV ``status`` 8 (simulated). After
``silence_timeout_s`` without an epoch, one TPV with mode 1 says the fix is
lost instead of letting clients coast on the last one. When the source is
lost (unplugged, connection reset) the clients get DEVICE
``activated: 0`` and a mode-1 TPV; when it is back, a DEVICE with its
activation time.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from markovgps.core.adaptive import LearnedModel
from markovgps.core.errors import DeviceError, EndOfSourceError, MarkovGpsError
from markovgps.daemon.service import gpsd_json
from markovgps.daemon.service.magnetic import declination_deg
from markovgps.daemon.service.nmea_fix import fix_sentences
from markovgps.daemon.service.server import GpsdServer
from markovgps.daemon.tracking.fix import SmoothedFix
from markovgps.daemon.tracking.fix_filter import FixFilter
from markovgps.daemon.tracking.stream import FixStream, StreamOutput
from markovgps.drivers.epoch import Epoch, FixMode, FixStatus
from markovgps.drivers.framing import Frame, Protocol
from markovgps.drivers.sky import Sky
from markovgps.drivers.sources.base import ByteSource, Chunk, EpochSource

log = logging.getLogger(__name__)

READ_TIMEOUT_S = 0.25
_BINARY = frozenset((Protocol.TSIP, Protocol.TSIP1, Protocol.DCOL))
#: Items handed from the reader thread to the event loop and not yet processed, at most.
MAX_IN_FLIGHT = 64


@dataclass
class PipelineCounters:
    """What went through the pipeline (cumulative)."""

    chunks: int = 0
    thread_items: int = 0  # items the reader thread handed to the event loop
    loop_items: int = 0  # items the event loop read itself from the descriptor
    epochs: int = 0
    skies: int = 0
    records: int = 0
    silences: int = 0
    errors: int = 0
    source_losses: int = 0
    last_epoch_mono_s: float | None = None


def learned_object(learned: LearnedModel) -> dict[str, object]:
    """The MARKOVGPS ``model`` member: the self-calibrated error model per axis.

    ``beta``/``sigmaU`` are the models in use (1/s, m); ``betaFit``/``sigmaUFit`` the
    latest estimates with the standard errors of their logarithms (about relative);
    ``fits``, ``swaps`` and ``spanS`` count what they rest on.
    """
    axes: dict[str, object] = {}
    for name, used, est in zip(
        ("east", "north", "up"), learned.in_use, learned.estimates, strict=True
    ):
        axes[name] = {
            "beta": used.beta_per_s,
            "sigmaU": used.sigma_u_m,
            "betaFit": est.beta_per_s,
            "betaLogSe": est.beta_log_se,
            "sigmaUFit": est.sigma_u_m,
            "sigmaULogSe": est.sigma_u_log_se,
        }
    return {"fits": learned.fits, "swaps": learned.swaps, "spanS": learned.span_s, **axes}


class Pipeline:
    """Runs one source through the decoder and the filter into ``server``.

    For a simulated source the true position (``source.truth``) goes into the extension
    object.
    """

    def __init__(
        self,
        source: ByteSource | EpochSource,
        server: GpsdServer,
        fix_filter: FixFilter,
        *,
        silence_timeout_s: float = 5.0,
        on_epoch: Callable[[SmoothedFix], None] | None = None,
        gps_week: int | None = None,
    ) -> None:
        self.source = source
        self.server = server
        self.stream = FixStream(source, fix_filter, on_frame=self._on_frame, gps_week=gps_week)
        self.silence_timeout_s = silence_timeout_s
        self.on_epoch = on_epoch
        self.path = source.path
        self.counters = PipelineCounters()
        self.finished = asyncio.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop = threading.Event()
        self._in_flight = threading.BoundedSemaphore(MAX_IN_FLIGHT)
        self._thread: threading.Thread | None = None
        self._watched_fd: int | None = None  # the descriptor the event loop reads
        self._given_back = threading.Event()  # the loop stopped reading it (or stop())
        self._loop_error: MarkovGpsError | None = None  # what ended the loop's reading
        self._silent = False
        self._active = False
        self._activated_s: float | None = None
        self._announced_driver = ""
        self._announced_protocol = ""

    @property
    def fix_filter(self) -> FixFilter:
        """The filter the epochs go through (a reload may put in a new one)."""
        assert self.stream.fix_filter is not None
        return self.stream.fix_filter

    @fix_filter.setter
    def fix_filter(self, fix_filter: FixFilter) -> None:
        self.stream.fix_filter = fix_filter

    # -- lifecycle ---------------------------------------------------------
    def start(self) -> None:
        """Open the source in the reader thread and start delivering."""
        self._loop = asyncio.get_running_loop()
        self._thread = threading.Thread(target=self._reader, name="markovgps-reader", daemon=True)
        self._thread.start()

    async def stop(self, timeout_s: float = 1.0) -> bool:
        """Stop the reader (closing the source unblocks most reads) and flush what is pending.

        Waits at most ``timeout_s`` for the reader thread; one stuck in a call that closing
        does not interrupt (a TCP ``connect`` to a host that does not answer) is abandoned:
        it is a daemon thread and finds the stop flag when the call returns. Returns True
        when the thread ended in time. Never raises.
        """
        self._stop.set()
        self._unwatch()
        self._given_back.set()
        with contextlib.suppress(Exception):
            self.source.close()
        deadline = time.monotonic() + timeout_s
        thread = self._thread
        while thread is not None and thread.is_alive() and time.monotonic() < deadline:
            await asyncio.sleep(0.02)  # polled: a join in an executor would outlive the loop
        ended = thread is None or not thread.is_alive()
        if not ended:
            log.warning("%s: reader still blocked after %.1f s: abandoned", self.path, timeout_s)
        try:
            self._deliver(self.stream.flush())
        except Exception:
            log.exception("%s: flushing the decoder at stop", self.path)
        return ended

    @property
    def active(self) -> bool:
        """True while the device is open and delivering."""
        return self._active

    @property
    def loop_fd(self) -> int | None:
        """The descriptor the event loop is reading (None while the reader thread reads)."""
        return self._watched_fd

    @property
    def reader_alive(self) -> bool:
        """True while the reader thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def on_source_state(self, active: bool, path: str) -> None:
        """State callback of a reconnecting source (called from the reader thread, or from
        the event loop when its read found the device gone)."""
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._device_changed, active)

    # -- reader thread -------------------------------------------------------
    def _reader(self) -> None:
        loop = self._loop
        assert loop is not None
        try:
            self.source.open()
        except DeviceError as exc:
            log.error("%s: cannot open: %s", self.path, exc)
            loop.call_soon_threadsafe(self.finished.set)
            return
        loop.call_soon_threadsafe(self.stream.apply_date_hint)
        # a reconnecting source opens with its device absent: listed, but not activated
        loop.call_soon_threadsafe(self._device_changed, self.source.connected, True)
        while not self._stop.is_set():
            try:
                if self._hand_over(loop):
                    continue
                item = self.source.read(READ_TIMEOUT_S)
            except EndOfSourceError:
                log.info("%s: end of source", self.path)
                break
            except DeviceError as exc:
                log.error("%s: %s", self.path, exc)
                break
            if item is None:
                continue
            # back-pressure: a source faster than the loop (a replay at speed=inf) waits
            # here instead of queueing without bound
            while not self._in_flight.acquire(timeout=READ_TIMEOUT_S):
                if self._stop.is_set():
                    break
            else:
                loop.call_soon_threadsafe(self._on_item, item)
        loop.call_soon_threadsafe(self._finish)

    def _hand_over(self, loop: asyncio.AbstractEventLoop) -> bool:
        """While the source has a descriptor, let the event loop read it; wait until the
        loop gives it back (True), re-raising what ended the loop's reading. False when
        there is no descriptor: the thread reads."""
        fd = self.source.fileno() if isinstance(self.source, ByteSource) else None
        if fd is None:
            return False
        self._given_back.clear()
        loop.call_soon_threadsafe(self._watch, fd)
        self._given_back.wait()
        error, self._loop_error = self._loop_error, None
        if error is not None:
            raise error
        return True

    def _finish(self) -> None:
        self._deliver(self.stream.flush())
        if not self._stop.is_set():
            self._device_changed(False)
        self.finished.set()

    # -- event loop side -------------------------------------------------------
    def _watch(self, fd: int) -> None:
        if self._stop.is_set():
            self._given_back.set()
            return
        assert self._loop is not None
        self._watched_fd = fd
        self._loop.add_reader(fd, self._on_readable)

    def _unwatch(self) -> None:
        fd, self._watched_fd = self._watched_fd, None
        if fd is not None and self._loop is not None:
            self._loop.remove_reader(fd)

    def _on_readable(self) -> None:
        """The watched descriptor is readable: one non-blocking read, processed at once."""
        fd = self._watched_fd
        try:
            item = self.source.read(0.0)
        except (EndOfSourceError, DeviceError) as exc:
            self._loop_error = exc
            item = None
        if item is not None:
            self.counters.loop_items += 1
            self._process(item)
        elif self._loop_error is not None or self.source.fileno() != fd:
            # the source was lost (a reconnecting source closed it) or has ended
            self._unwatch()
            self._given_back.set()

    def _on_item(self, item: Chunk | Epoch) -> None:
        self._in_flight.release()
        self.counters.thread_items += 1
        self._process(item)

    def _process(self, item: Chunk | Epoch) -> None:
        try:
            if isinstance(item, Chunk):
                self.counters.chunks += 1
            self._deliver(self.stream.process(item))
        except MarkovGpsError as exc:  # never let one bad item stop the daemon
            self.counters.errors += 1
            log.warning("%s: item skipped: %s", self.path, exc)

    def _on_frame(self, frame: Frame) -> None:
        if self._active and frame.protocol != self._announced_protocol:
            self._announced_protocol = frame.protocol
            if self._driver_name() != self._announced_driver:
                self._announce(active=True)  # gpsd: a DEVICE when the driver is identified
        if frame.protocol is Protocol.NMEA:
            self.server.publish_nmea(frame.raw, device=self.path)
        elif frame.protocol in _BINARY:
            self.server.publish_raw(frame.raw, device=self.path)

    def _deliver(self, outputs: list[StreamOutput]) -> None:
        for report in outputs:
            if isinstance(report, SmoothedFix):
                self._publish_fix(report)
            elif isinstance(report, Sky):
                self.counters.skies += 1
                sky = gpsd_json.sky_object(report)
                if sky is not None:
                    self.server.publish_sky(sky)
            else:
                self.counters.records += 1

    def _publish_fix(self, smoothed: SmoothedFix) -> None:
        self.counters.epochs += 1
        self.counters.last_epoch_mono_s = time.monotonic()
        self._silent = False
        epoch = smoothed.raw
        status = None if self.source.live else FixStatus.SIMULATED
        fix = smoothed.epoch
        server = self.server
        magvar = None
        if fix.magvar_deg is None and fix.has_position and fix.time_s is not None:
            assert fix.lat_deg is not None and fix.lon_deg is not None
            magvar = declination_deg(fix.lat_deg, fix.lon_deg, fix.time_s)  # as gpsd does
        server.publish_tpv(
            gpsd_json.tpv_object(
                fix,
                device=self.path,
                uncertainty=smoothed.uncertainty,
                status=status,
                magvar_deg=magvar,
            )
        )
        if smoothed.uncertainty is not None:
            server.publish_gst(
                gpsd_json.gst_from_uncertainty(
                    smoothed.uncertainty, device=self.path, time_s=fix.time_s
                ),
                extension=True,
            )
        elif epoch.sigmas is not None:
            gst = gpsd_json.gst_object(epoch.sigmas, device=self.path, time_s=epoch.time_s)
            if gst is not None:
                server.publish_gst(gst)
        if smoothed.report is not None:
            ext: dict[str, Any] = gpsd_json.markovgps_object(
                smoothed.report, raw=smoothed.raw, device=self.path
            )
            learned = self.fix_filter.learned
            if learned is not None:
                ext["model"] = learned_object(learned)
            if epoch.time_s is not None:
                true = self.source.truth(epoch.time_s)
                if true is not None:
                    ext.update(trueLat=true[0], trueLon=true[1], trueAlt=true[2])
            server.publish_extension(ext)
        if fix.mode >= FixMode.FIX_2D:
            server.publish_smoothed_nmea(fix_sentences(fix, smoothed.uncertainty))
        if self.on_epoch is not None:
            self.on_epoch(smoothed)

    def _device_changed(self, active: bool, first: bool = False) -> None:
        """The device came or went; ``first``: the state after the first open."""
        if active == self._active and not first:
            return
        if first and active == self._active and self.path in self.server.devices:
            return  # the state callback told it already
        self._active = active
        if not active and not first:
            self.counters.source_losses += 1
        self._activated_s = time.time() if active else None
        self._announce(active)

    def _announce(self, active: bool) -> None:
        """The DEVICE object for the source as it is now, to the server."""
        driver = self._announced_driver = self._driver_name()
        line = self.source.serial_line
        dev = gpsd_json.device_object(
            self.path,
            driver=driver,
            activated_s=self._activated_s,
            deactivated=not active,
            native=0 if driver in ("NMEA0183", "gpsd") else 1,  # gpsd: 0 NMEA, 1 binary
            bps=line.baud if line is not None else None,
            parity=line.parity if line is not None else None,
            stopbits=int(line.stopbits) if line is not None else None,
            cycle_s=1.0,
        )
        self.server.device_changed(dev, activated=active)

    def _driver_name(self) -> str:
        frames = self.stream.decoder_counters.frames
        if not frames:
            return "NMEA0183" if isinstance(self.source, ByteSource) else "gpsd"
        top = max(frames, key=lambda k: frames[k])
        return {"nmea": "NMEA0183", "tsip": "Trimble TSIP", "tsip1": "Trimble TSIPv1",
                "dcol": "Trimble DCOL"}.get(top, top)  # fmt: skip

    def check_silence(self) -> None:
        """Called periodically: after the silence timeout, say the fix is lost (once)."""
        last = self.counters.last_epoch_mono_s
        if self._silent or last is None:
            return
        if time.monotonic() - last > self.silence_timeout_s:
            self._silent = True
            self.counters.silences += 1
            self.server.publish_tpv(gpsd_json.tpv_no_fix(self.path, time_s=time.time()))
