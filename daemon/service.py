"""The running daemon: configuration -> source, filter, server; signals, state, systemd.

:class:`Service` builds the pipeline of :mod:`markovgps.daemon.pipeline` from a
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

from markovgps.core.adaptive import AdaptiveConfig
from markovgps.core.errors import ConfigError
from markovgps.drivers.recording import Recorder, RecordingTee
from markovgps.drivers.sources import open_source
from markovgps.drivers.sources.base import ByteSource, EpochSource

from . import confidence, sdnotify
from .config import (
    Config,
    Overrides,
    bank_design,
    gst_scaler,
    load_daemon_config,
    parse_host_port,
    tracker_design,
)
from .fix_filter import FilterSettings, FixFilter
from .pipeline import Pipeline
from .server import GpsdServer

log = logging.getLogger(__name__)

STATE_FILE = "filter-state.json"
TICK_S = 0.25


def filter_settings(cfg: Config) -> FilterSettings:
    """The :class:`FilterSettings` of a configuration."""
    f, fr = cfg.filter, cfg.frame
    reference = None
    if fr.reference.value == "fixed":
        assert fr.lat_deg is not None and fr.lon_deg is not None
        reference = (fr.lat_deg, fr.lon_deg, fr.alt_m or 0.0)
    return FilterSettings(
        gate_probability=f.gate_probability if f.gate else None,
        outage_limit_s=f.outage_limit_s,
        reject_streak_reset=f.reject_streak_reset,
        rtk_passthrough=f.rtk_passthrough,
        reset_on_quality_change=f.reset_on_quality_change,
        reanchor_distance_m=fr.reanchor_distance_m,
        reference=reference,
    )


def make_filter(cfg: Config) -> FixFilter:
    """A fresh :class:`FixFilter` for ``cfg`` (self-calibrating when
    ``filter.error.source = "adaptive"``, seeded with the configured error models)."""
    scaler = gst_scaler(cfg)
    if not cfg.measurement.use_gst:
        scaler.lo = scaler.hi = 1.0
    err = cfg.filter.error
    adaptive = None
    if err.source.value == "adaptive":
        adaptive = AdaptiveConfig(
            beta_range_per_s=err.adaptive_beta_range_per_s,
            sigma_u_range_m=err.adaptive_sigma_u_range_m,
        )
    tracker = tracker_design(cfg) if adaptive is None else None
    return FixFilter(bank_design(cfg), scaler, filter_settings(cfg), adaptive, tracker)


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


def load_state(path: Path) -> dict[str, object] | None:
    """The saved state, or None when there is none or it is unreadable (logged)."""
    try:
        with path.open() as f:
            state = json.load(f)
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        log.warning("ignoring unreadable filter state %s: %s", path, exc)
        return None
    return state if isinstance(state, dict) else None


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
        self.fix_filter = make_filter(cfg)
        self.pipeline: Pipeline | None = None
        self._stop = asyncio.Event()
        self._last_save_mono_s = time.monotonic()

    # -- building blocks -----------------------------------------------------
    def _open_source(self) -> ByteSource | EpochSource:
        cfg = self.cfg
        setup = [bytes.fromhex(h) for h in cfg.device.setup]
        source = open_source(cfg.device.uri, setup=setup, on_state=self._on_source_state)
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

    def _start_pipeline(self) -> None:
        source = self._open_source()
        truth = getattr(source, "truth", None)
        self.pipeline = Pipeline(
            source,
            self.server,
            self.fix_filter,
            silence_timeout_s=self.cfg.device.silence_timeout_s,
            truth=truth if callable(truth) else None,
        )
        self.pipeline.start()

    async def _start_listeners(self) -> list[str]:
        listen = self.cfg.listen
        return await self.server.start_listeners(
            tcp=[parse_host_port(t) for t in listen.tcp],
            unix=list(listen.unix),
            nmea_tcp=[parse_host_port(t) for t in listen.nmea_tcp],
        )

    # -- state -------------------------------------------------------------
    @property
    def state_path(self) -> Path:
        return state_directory(self.cfg) / STATE_FILE

    def _restore_state(self) -> None:
        state = load_state(self.state_path)
        if state is None:
            return
        st = self.cfg.state
        if self.fix_filter.restore(state, max_age_s=st.max_age_s, max_distance_m=st.max_distance_m):
            log.info(
                "filter state from %s armed: applied at the first fix if it agrees", self.state_path
            )
        else:
            log.info("filter state in %s is for another model: not restored", self.state_path)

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
        """SIGHUP: validate the configuration again; keep the old one if the new one is bad."""
        try:
            new = load_daemon_config(self.config_path, self.overrides)
        except ConfigError as exc:
            log.error("reload refused, keeping the running configuration:\n%s", exc)
            sdnotify.status("reload refused: configuration invalid (see the log)")
            return
        old, self.cfg = self.cfg, new
        logging.getLogger().setLevel(new.log.level.value.upper())
        snap = self.fix_filter.snapshot()
        self.fix_filter = make_filter(new)
        if snap is not None:
            self.fix_filter.restore(
                snap, max_age_s=new.state.max_age_s, max_distance_m=new.state.max_distance_m
            )
        if new.listen != old.listen:
            log.warning("listener changes take effect at the next restart")
        if self.pipeline is not None:
            if new.device != old.device or new.recording != old.recording:
                await self.pipeline.stop()
                self._start_pipeline()
            else:
                self.pipeline.fix_filter = self.fix_filter
                self.pipeline.silence_timeout_s = new.device.silence_timeout_s
        log.info("configuration reloaded from %s", new.loaded_from)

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
            sdnotify.stopping()
            ticker.cancel()
            watchdog.cancel()
            if self.pipeline is not None:
                await asyncio.wait_for(self.pipeline.stop(), 1.5)
            self._save_state()
            await self.server.close()
        return 0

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
