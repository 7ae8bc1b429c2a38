"""The running daemon: configuration -> source, filter, server; signals, state, systemd.

:class:`Service` builds the pipeline of :mod:`markovgps.daemon.service.pipeline` from a
validated :class:`~markovgps.daemon.config.Config` and runs it until SIGTERM or
SIGINT (exit 0 within about two seconds; the recorder is flushed and the
filter state saved). SIGHUP reloads the configuration: the new file is
validated first and a bad one leaves the old configuration running; a valid
one is applied by rebuilding the filter (its state carried over when the
model is unchanged) and, when the device or the listeners changed, by
reopening them.

Filter state: the filter takes about an hour to converge, so its state is
saved every ``state.save_interval_s`` and at shutdown to
``$STATE_DIRECTORY/filter-state.json`` (or ``state.directory``), atomically,
and restored at start when it is younger than ``state.max_age_s`` and the
first fix lies within ``state.max_distance_m`` of it.

systemd: READY=1 once the listeners are bound and the device was opened (or
its first attempt ran); WATCHDOG=1 at half of WATCHDOG_USEC from the event
loop, skipped when the reader thread has stopped delivering; STATUS= lines
with the device state, epochs, clients and gated epochs.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import signal
import tempfile
import time
from pathlib import Path

from markovgps.core import confidence
from markovgps.core.errors import ConfigError
from markovgps.daemon.config import (
    Config,
    Overrides,
    load_daemon_config,
)
from markovgps.daemon.service import sdnotify
from markovgps.daemon.service.listeners import ListenError, open_listeners
from markovgps.daemon.service.pipeline import Pipeline
from markovgps.daemon.service.server import GpsdServer
from markovgps.daemon.service.socket_activation import listen_sockets
from markovgps.daemon.tracking.build import filter_from_config
from markovgps.daemon.tracking.saved_state import read_state_file
from markovgps.drivers.recording import Recorder, RecordingTee
from markovgps.drivers.sources import open_source
from markovgps.drivers.sources.base import ByteSource, EpochSource

log = logging.getLogger(__name__)

STATE_FILE = "filter-state.json"
TICK_S = 0.25
#: What a SIGTERM may take at most, end to end (systemd's TimeoutStopSec is far longer).
STOP_BUDGET_S = 1.6


def state_directory(cfg: Config) -> Path:
    """systemd's $STATE_DIRECTORY when set (DynamicUser), else ``state.directory``."""
    env = os.environ.get("STATE_DIRECTORY")
    return Path(env.split(":")[0]) if env else Path(cfg.state.directory)


def save_state(path: Path, state: dict[str, object]) -> None:
    """Write ``state`` as JSON to ``path`` atomically (temporary file, fsync, rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".filter-state.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump({**state, "saved_unix_s": time.time()}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


class Service:
    """One daemon: one device, its filter and its listeners (see the module docstring)."""

    def __init__(
        self, cfg: Config, *, config_path: Path | None = None, overrides: Overrides | None = None
    ) -> None:
        self.cfg = cfg
        self.config_path = config_path
        self.overrides = overrides or Overrides()
        self.server = GpsdServer(
            max_clients=cfg.listen.max_clients, client_buffer_bytes=cfg.listen.client_queue_bytes
        )
        self.fix_filter = filter_from_config(cfg)
        self.pipeline: Pipeline | None = None
        self._stop = asyncio.Event()
        self._last_save_mono_s = time.monotonic()

    # -- building blocks -----------------------------------------------------
    def _open_source(self, cfg: Config | None = None) -> ByteSource | EpochSource:
        """The (unopened) source of ``cfg`` (default: the running configuration), with its
        recorder; raises UriError or OSError (a recording directory it cannot create)."""
        cfg = cfg or self.cfg
        source = open_source(
            cfg.device.parsed_uri, setup=cfg.device.setup_bytes, on_state=self._on_source_state
        )
        if cfg.recording.enabled and isinstance(source, ByteSource):
            out = Path(cfg.recording.directory) / time.strftime(
                "markovgps-%Y%m%dT%H%M%SZ.rec", time.gmtime()
            )
            out.parent.mkdir(parents=True, exist_ok=True)
            recorder = Recorder(
                out,
                source.path,
                live=source.live,
                max_bytes=cfg.recording.rotate_bytes,
                max_age_s=cfg.recording.rotate_s,
            )
            source = RecordingTee(source, recorder)
        return source

    def _on_source_state(self, active: bool, path: str) -> None:
        if self.pipeline is not None:
            self.pipeline.on_source_state(active, path)

    def _start_pipeline(self, source: ByteSource | EpochSource | None = None) -> None:
        source = source or self._open_source()
        self.pipeline = Pipeline(
            source,
            self.server,
            self.fix_filter,
            silence_timeout_s=self.cfg.device.silence_timeout_s,
            gps_week=self.cfg.device.gps_week,
        )
        self.pipeline.start()

    async def _start_listeners(self) -> list[str]:
        """systemd's sockets when it passed any, else the configured listeners (a default
        one that cannot be created is skipped; a named one raises ListenError)."""
        activated = listen_sockets()
        if activated:
            return await self.server.start_listeners(activated=activated)
        try:
            return await open_listeners(self.server, self.cfg.listen)
        except ListenError:
            await self.server.close()
            raise

    # -- state -------------------------------------------------------------
    @property
    def state_path(self) -> Path:
        return state_directory(self.cfg) / STATE_FILE

    def _restore_state(self) -> None:
        try:  # only a regular file, opened without blocking
            state = read_state_file(self.state_path)
        except FileNotFoundError:
            return
        except ValueError as exc:
            log.warning("filter state %s not used: %s", self.state_path, exc)
            return
        st = self.cfg.state
        origin = f"filter state {self.state_path}"
        if self.fix_filter.restore(
            state, max_age_s=st.max_age_s, max_distance_m=st.max_distance_m, origin=origin
        ):
            log.info("%s armed: applied at the first fix if it agrees", origin)

    def _save_state(self) -> None:
        snap = self.fix_filter.snapshot()
        if snap is None:
            return
        try:
            save_state(self.state_path, snap)
        except OSError as exc:
            log.warning("cannot save the filter state to %s: %s", self.state_path, exc)
        self._last_save_mono_s = time.monotonic()

    # -- signals -------------------------------------------------------------
    def request_stop(self) -> None:
        """SIGTERM / SIGINT."""
        self._stop.set()

    async def reload(self) -> None:
        """SIGHUP: the configuration is validated and applied as a whole, or not at all.

        Everything the new configuration needs (its filter, its source and recorder when the
        device or the recording changed) is built before anything is replaced; when any of
        it fails the running configuration stays, untouched. The log says which happened.
        Never raises (it runs as a task of its own).
        """
        try:
            new = load_daemon_config(self.config_path, self.overrides)
        except ConfigError as exc:
            log.error("reload refused, keeping the running configuration:\n%s", exc)
            sdnotify.status("reload refused: configuration invalid (see the log)")
            return
        old = self.cfg
        restart_source = self.pipeline is not None and (
            new.device != old.device or new.recording != old.recording
        )
        source: ByteSource | EpochSource | None = None
        try:
            fix_filter = filter_from_config(new)
            if restart_source:
                source = self._open_source(new)
        except Exception as exc:  # anything: the running configuration must survive it
            if source is not None:
                with contextlib.suppress(Exception):
                    source.close()
            log.error(
                "reload not applied, keeping the running configuration: %s: %s",
                new.loaded_from,
                exc,
            )
            sdnotify.status("reload not applied (see the log)")
            return
        # -- from here on nothing that can fail on the new configuration's account
        snap = self.fix_filter.snapshot()
        if snap is not None:
            fix_filter.restore(
                snap, max_age_s=new.state.max_age_s, max_distance_m=new.state.max_distance_m
            )
        self.cfg, self.fix_filter = new, fix_filter
        logging.getLogger().setLevel(new.log.level.value.upper())
        if new.listen != old.listen:
            log.warning("listener changes take effect at the next restart")
        if self.pipeline is not None:
            if source is not None:
                await self.pipeline.stop()
                self.server.device_removed(self.pipeline.path)
                self._start_pipeline(source)
            else:
                self.pipeline.fix_filter = fix_filter
                self.pipeline.silence_timeout_s = new.device.silence_timeout_s
        log.info(
            "configuration reloaded from %s: applied%s",
            new.loaded_from,
            " (device reopened)" if source is not None else "",
        )

    # -- the run -------------------------------------------------------------
    async def run(self) -> int:
        """Serve until stopped; returns the exit status."""
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, self.request_stop)
        loop.add_signal_handler(signal.SIGHUP, lambda: loop.create_task(self.reload()))
        described = await self._start_listeners()
        log.info("listening on %s", ", ".join(described))
        self._restore_state()
        confidence.warm_up()  # the TPV's 95 % radii: their tables, before the first fix
        self._start_pipeline()
        assert self.pipeline is not None
        sdnotify.ready(f"serving {self.pipeline.path} on {', '.join(described)}")
        watchdog = loop.create_task(sdnotify.watchdog_loop(self._alive))
        ticker = loop.create_task(self._tick())
        try:
            await self._stop.wait()
        finally:
            await self._shut_down(ticker, watchdog)
        return 0

    async def _shut_down(self, *tasks: asyncio.Task[None]) -> None:
        """Stop everything within :data:`STOP_BUDGET_S`, whatever the source is doing: a
        reader stuck in a blocking call is abandoned, the state is saved and the recording
        closed (by the source's close) in any case. Never raises."""
        sdnotify.stopping()
        for task in tasks:
            task.cancel()
        if self.pipeline is not None:
            await self.pipeline.stop(STOP_BUDGET_S / 2)
        self._save_state()
        try:
            await asyncio.wait_for(self.server.close(), STOP_BUDGET_S / 4)
        except TimeoutError:
            log.warning("closing the listeners took over %.1f s", STOP_BUDGET_S / 4)

    def _alive(self) -> bool:
        p = self.pipeline
        return p is not None and (p.finished.is_set() or p.reader_alive)

    async def _tick(self) -> None:
        last_status = 0.0
        while True:
            await asyncio.sleep(TICK_S)
            p = self.pipeline
            if p is None:
                continue
            p.check_silence()
            now = time.monotonic()
            if now - self._last_save_mono_s >= self.cfg.state.save_interval_s:
                self._save_state()
            if now - last_status >= 5.0:
                last_status = now
                c, fc = p.counters, self.fix_filter.counters
                sdnotify.status(
                    f"{p.path}: {'active' if p.active else 'waiting'}; {c.epochs} epochs, "
                    f"{fc.gated} gated; {self.server.client_count} clients"
                )
