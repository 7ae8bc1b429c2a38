"""Fix latency, CPU and memory of ``markovgps run`` against Debian's gpsd, measured in one run.

The same 10 Hz NMEA stream (GGA + RMC + GST per epoch, in that order every epoch, times 0.1 s
apart, a static position with seeded white noise of 0.3 m, 0.6 m in height) goes through two
pseudo-terminals: one read by our daemon (``markovgps run`` with device ``serial:<pty>``), one
by gpsd (``gpsd -N -n -b``: read-only, as gpsfake runs it). Each epoch is one ``write`` per pty
(the two in alternating order), its time taken with ``time.perf_counter`` right after the write
returns. Plain socket clients on loopback send ``?WATCH={"enable":true,"json":true}``; a TPV is
stamped when ``select`` reports its socket readable and matched to its epoch by its ``time``
member. One thread does all of it (writes on schedule, reads in between), so the two daemons
are treated alike. Both first get a warm-up: gpsd hunts for the line speed, and both learn the
cycle's last sentence (GST), at which they then report.

Two phases of ``--epochs`` epochs each: one client per daemon, then ten. Prints ``name: value``
lines per daemon and phase:

* ``<daemon>_<n>c_latency_{median,p95,p99,max}_ms``: last byte written -> TPV received (over
  every client's first TPV of each epoch), ``..._tpvs_per_epoch`` and ``..._missed_epochs``;
  with several clients also ``..._{first,last}_client_median_ms`` (per epoch, the earliest and
  the latest client: the fan-out);
* ``<daemon>_<n>c_cpu_percent``: utime + stime (``/proc/PID/stat``) over the phase, per cent
  of one core;
* ``<daemon>_<n>c_rss_mb`` (VmRSS at the phase's end) and ``<daemon>_hwm_mb`` (VmHWM);
* ``ratio_<n>c_<figure>_ours_to_gpsd`` and the targets with PASS/FAIL: our median no higher
  than gpsd's, our p99 at most twice gpsd's, our peak resident memory under 80 MB.

Only loopback and a temporary directory are used; both daemons are stopped and the directory
removed on exit, error or SIGTERM. Bounded: about ``2 * epochs / 10 + 20`` seconds.

Run: ``.venv/bin/python bench/latency.py [--epochs 600]``.
"""

from __future__ import annotations

import argparse
import calendar
import contextlib
import json
import math
import os
import platform
import random
import re
import selectors
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import tty
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType

from markovgps.drivers.nmea_out import gga_sentence, gst_sentence, rmc_sentence

RATE_HZ = 10.0
PERIOD_S = 1.0 / RATE_HZ
WATCH = b'?WATCH={"enable":true,"json":true}\n'
WARMUP_MIN_EPOCHS = 30  # consecutive epochs with a TPV from both before measuring
WARMUP_MAX_S = 30.0
START_TIMEOUT_S = 15.0
SETTLE_EPOCHS = 10  # after connecting more clients, not measured
MEMORY_TARGET_MB = 80.0
P99_TARGET_RATIO = 2.0
LAT_DEG, LON_DEG, ALT_MSL_M = 52.5163, 13.3777, 34.0


# ---------------------------------------------------------------------------------------------
# the stream


def epoch_bytes(time_s: float, rng: random.Random) -> bytes:
    """GGA + RMC + GST of one epoch at POSIX time ``time_s`` (s); white position noise."""
    lat_deg = LAT_DEG + rng.gauss(0.0, 0.3) / 111_320.0
    lon_deg = LON_DEG + rng.gauss(0.0, 0.3) / (111_320.0 * math.cos(math.radians(LAT_DEG)))
    alt_m = ALT_MSL_M + rng.gauss(0.0, 0.6)
    return (
        gga_sentence(time_s=time_s, lat_deg=lat_deg, lon_deg=lon_deg, quality=1,
                     alt_msl_m=alt_m, geoid_sep_m=39.5, satellites_used=10, hdop=0.9)
        + rmc_sentence(time_s=time_s, valid=True, lat_deg=lat_deg, lon_deg=lon_deg,
                       speed_mps=0.02, track_deg=90.0)
        + gst_sentence(time_s=time_s, rms_m=1.1, major_m=0.9, minor_m=0.7, orient_deg=30.0,
                       sigma_lat_m=0.8, sigma_lon_m=0.7, sigma_alt_m=1.5)
    )  # fmt: skip


def time_key_ms(time_s: float) -> int:
    """An epoch's key: its time in integer milliseconds."""
    return math.floor(time_s * 1000.0 + 0.5)


_ISO = re.compile(r"(\d{4})-(\d\d)-(\d\d)T(\d\d):(\d\d):(\d\d)(?:\.(\d+))?Z")


def tpv_key_ms(stamp: object) -> int | None:
    """The key of a TPV's ``time`` member (``YYYY-MM-DDTHH:MM:SS.sssZ``), or None."""
    m = _ISO.fullmatch(stamp) if isinstance(stamp, str) else None
    if m is None:
        return None
    whole = calendar.timegm(tuple(int(g) for g in m.groups()[:6]))
    fraction_ms = round(float("0." + (m.group(7) or "0")) * 1000.0)
    return whole * 1000 + fraction_ms


# ---------------------------------------------------------------------------------------------
# the peers


@dataclass
class Client:
    """One watcher: arrival times (perf_counter s) of each epoch's first TPV, TPV counts."""

    sock: socket.socket
    buf: bytes = b""
    first_s: dict[int, float] = field(default_factory=dict)
    tpvs: dict[int, int] = field(default_factory=dict)

    def on_data(self, data: bytes, now_s: float) -> None:
        self.buf += data
        *lines, self.buf = self.buf.split(b"\n")
        for line in lines:
            if not line.startswith(b'{"class":"TPV"'):
                continue
            key = tpv_key_ms(json.loads(line).get("time"))
            if key is not None:
                self.first_s.setdefault(key, now_s)
                self.tpvs[key] = self.tpvs.get(key, 0) + 1


@dataclass
class Peer:
    """A daemon under test: its process, its pty master, its clients, its write times."""

    name: str
    proc: subprocess.Popen[bytes]
    master_fd: int
    port: int
    clients: list[Client] = field(default_factory=list)
    written_s: dict[int, float] = field(default_factory=dict)


def free_port() -> int:
    with socket.create_server(("127.0.0.1", 0)) as probe:
        return int(probe.getsockname()[1])


def connect(port: int, deadline_s: float) -> socket.socket:
    while True:
        try:
            sock = socket.create_connection(("127.0.0.1", port), 1.0)
            break
        except OSError:
            if time.monotonic() > deadline_s:
                raise
            time.sleep(0.05)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sock.sendall(WATCH)
    sock.setblocking(False)
    return sock


def open_pty() -> tuple[int, int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)
    return master, slave, os.ttyname(slave)


def our_config(tmp: Path, port: int, device: str) -> Path:
    path = tmp / "markovgps.toml"
    path.write_text(
        f"""[device]
uri = "serial:{device}?baud=38400"
[listen]
tcp = ["127.0.0.1:{port}"]
unix = []
[state]
directory = "{tmp / "state"}"
[log]
level = "warning"
"""
    )
    return path


def cpu_ticks(pid: int) -> int:
    """utime + stime of a process (all threads), clock ticks."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    fields = stat[stat.rindex(")") + 2 :].split()
    return int(fields[11]) + int(fields[12])


def status_kb(pid: int, key: str) -> int:
    """A ``kB`` line (VmRSS, VmHWM) of ``/proc/PID/status``."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"process {pid} has no {key} (it exited)")


def gpsd_version(gpsd: str) -> str:
    out = subprocess.run([gpsd, "-V"], capture_output=True, text=True, timeout=10, check=False)
    return (out.stdout or out.stderr).strip().split(": ", 1)[-1]


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


# ---------------------------------------------------------------------------------------------
# the run


class Bench:
    """Feeds both peers from one loop (no threads): writes on schedule, reads in between."""

    def __init__(self, peers: list[Peer], seed: int) -> None:
        self.peers = peers
        self.rng = random.Random(seed)
        self.sel = selectors.DefaultSelector()
        self.start_time_s = float(math.floor(time.time()))
        self.index = 0
        self.next_write_s = time.perf_counter()
        for peer in peers:  # drain whatever a daemon writes to its "receiver"
            self.sel.register(peer.master_fd, selectors.EVENT_READ, None)

    def add_client(self, peer: Peer, deadline_s: float) -> None:
        client = Client(connect(peer.port, deadline_s))
        peer.clients.append(client)
        self.sel.register(client.sock, selectors.EVENT_READ, client)

    def write_epoch(self) -> int:
        time_s = self.start_time_s + self.index * PERIOD_S
        data = epoch_bytes(time_s, self.rng)
        key = time_key_ms(time_s)
        order = self.peers if self.index % 2 == 0 else self.peers[::-1]
        for peer in order:
            os.write(peer.master_fd, data)
            peer.written_s[key] = time.perf_counter()
        self.index += 1
        self.next_write_s += PERIOD_S
        return key

    def run_epochs(self, count: int) -> list[int]:
        """Write ``count`` epochs at 10 Hz, reading clients meanwhile; the keys written."""
        keys: list[int] = []
        self.next_write_s = max(self.next_write_s, time.perf_counter())
        while len(keys) < count:
            self.poll(self.next_write_s)
            keys.append(self.write_epoch())
        self.poll(time.perf_counter() + 2 * PERIOD_S)  # the last epoch's reports
        return keys

    def poll(self, until_s: float) -> None:
        while (wait_s := until_s - time.perf_counter()) > 0:
            ready = self.sel.select(wait_s)
            now_s = time.perf_counter()  # when the data was there, for all of this batch
            for key, _ in ready:
                try:
                    data = os.read(key.fd, 65536)
                except BlockingIOError:
                    continue
                except OSError:  # a pty whose other side is gone (EIO)
                    data = b""
                if not data:
                    self.sel.unregister(key.fileobj)
                elif key.data is not None:  # a pty master's bytes are discarded
                    key.data.on_data(data, now_s)

    def warm_up(self) -> int:
        """Feed until both peers delivered TPVs for the last WARMUP_MIN_EPOCHS epochs."""
        deadline_s = time.monotonic() + WARMUP_MAX_S
        keys: list[int] = []
        while time.monotonic() < deadline_s:
            keys += self.run_epochs(10)
            recent = keys[-WARMUP_MIN_EPOCHS:]
            if len(recent) == WARMUP_MIN_EPOCHS and all(
                all(k in p.clients[0].tpvs for k in recent[:-2]) for p in self.peers
            ):
                return len(keys)
        stuck = [p.name for p in self.peers if not p.clients[0].tpvs]
        raise RuntimeError(f"no steady TPVs after {WARMUP_MAX_S:.0f} s warm-up from {stuck}")


@dataclass(frozen=True, slots=True)
class PhaseFigures:
    """One peer's figures over one phase (latencies in ms)."""

    latencies_ms: list[float]  # every client's, ascending
    first_client_ms: list[float]  # per epoch, the earliest client's, ascending
    last_client_ms: list[float]  # per epoch, the latest client's, ascending
    tpvs_per_epoch: float
    missed_epochs: int
    cpu_percent: float
    rss_mb: float


def percentile(sorted_values: list[float], q: float) -> float:
    """Nearest-rank percentile (q in 0..1) of an ascending list."""
    rank = max(1, math.ceil(q * len(sorted_values)))
    return sorted_values[min(rank, len(sorted_values)) - 1]


def phase(bench: Bench, epochs: int) -> dict[str, PhaseFigures]:
    ticks0 = {p.name: cpu_ticks(p.proc.pid) for p in bench.peers}
    t0 = time.monotonic()
    keys = bench.run_epochs(epochs)
    wall_s = time.monotonic() - t0
    hz = os.sysconf("SC_CLK_TCK")
    out = {}
    for p in bench.peers:
        if p.proc.poll() is not None:
            raise RuntimeError(f"{p.name} exited with status {p.proc.returncode}")
        latencies, counts, missed = [], [], 0
        first, last = [], []
        for k in keys:
            per_epoch = []
            for c in p.clients:
                if k in c.first_s:
                    per_epoch.append((c.first_s[k] - p.written_s[k]) * 1e3)
                    counts.append(c.tpvs[k])
                else:
                    missed += 1
            latencies += per_epoch
            if per_epoch:
                first.append(min(per_epoch))
                last.append(max(per_epoch))
        out[p.name] = PhaseFigures(
            latencies_ms=sorted(latencies),
            first_client_ms=sorted(first),
            last_client_ms=sorted(last),
            tpvs_per_epoch=sum(counts) / max(1, len(counts)),
            missed_epochs=missed,
            cpu_percent=100.0 * (cpu_ticks(p.proc.pid) - ticks0[p.name]) / hz / wall_s,
            rss_mb=status_kb(p.proc.pid, "VmRSS") / 1024.0,
        )
    return out


def report(tag: str, figures: dict[str, PhaseFigures]) -> dict[str, float]:
    """Print one phase's lines; returns ``<peer>_<figure>`` values for the targets."""
    values: dict[str, float] = {}
    for name, f in figures.items():
        lat = f.latencies_ms or [math.nan]
        values |= {
            f"{name}_median": percentile(lat, 0.5),
            f"{name}_p95": percentile(lat, 0.95),
            f"{name}_p99": percentile(lat, 0.99),
            f"{name}_cpu": f.cpu_percent,
            f"{name}_rss": f.rss_mb,
        }
        print(f"{name}_{tag}_latency_median_ms: {values[f'{name}_median']:.3f}")
        print(f"{name}_{tag}_latency_p95_ms: {values[f'{name}_p95']:.3f}")
        print(f"{name}_{tag}_latency_p99_ms: {values[f'{name}_p99']:.3f}")
        print(f"{name}_{tag}_latency_max_ms: {lat[-1]:.3f}")
        print(f"{name}_{tag}_latency_samples: {len(f.latencies_ms)}")
        if len(f.latencies_ms) > len(f.first_client_ms):  # several clients: the fan-out
            first, last = f.first_client_ms or [math.nan], f.last_client_ms or [math.nan]
            print(f"{name}_{tag}_first_client_median_ms: {percentile(first, 0.5):.3f}")
            print(f"{name}_{tag}_last_client_median_ms: {percentile(last, 0.5):.3f}")
        print(f"{name}_{tag}_tpvs_per_epoch: {f.tpvs_per_epoch:.3f}")
        print(f"{name}_{tag}_missed_epochs: {f.missed_epochs}")
        print(f"{name}_{tag}_cpu_percent: {f.cpu_percent:.2f}")
        print(f"{name}_{tag}_rss_mb: {f.rss_mb:.1f}")
    for figure in ("median", "p95", "p99", "cpu", "rss"):
        gpsd_value = values[f"gpsd_{figure}"]
        ratio = values[f"ours_{figure}"] / gpsd_value if gpsd_value else math.inf
        print(f"ratio_{tag}_{figure}_ours_to_gpsd: {ratio:.2f}")
    return values


def targets(tag: str, v: dict[str, float]) -> None:
    def verdict(ok: bool) -> str:
        return "PASS" if ok else "FAIL"

    print(
        f"target_{tag}_median_not_above_gpsd: {verdict(v['ours_median'] <= v['gpsd_median'])}"
        f" (ours {v['ours_median']:.3f} ms, gpsd {v['gpsd_median']:.3f} ms)"
    )
    limit = P99_TARGET_RATIO * v["gpsd_p99"]
    print(
        f"target_{tag}_p99_at_most_twice_gpsd: {verdict(v['ours_p99'] <= limit)}"
        f" (ours {v['ours_p99']:.3f} ms, limit {limit:.3f} ms)"
    )


@contextlib.contextmanager
def peers_running(tmp: Path) -> Iterator[list[Peer]]:
    """Start gpsd and our daemon on their own ptys and ports; stop them and close the ptys."""
    gpsd = shutil.which("gpsd") or "/usr/sbin/gpsd"
    fds: list[int] = []
    procs: list[subprocess.Popen[bytes]] = []
    try:
        peers = []
        g_master, g_slave, g_path = open_pty()
        o_master, o_slave, o_path = open_pty()
        fds += [g_master, g_slave, o_master, o_slave]
        g_port, o_port = free_port(), free_port()
        gpsd_log = (tmp / "gpsd.log").open("wb")
        procs.append(
            subprocess.Popen(
                [gpsd, "-N", "-n", "-b", "-S", str(g_port), "-F", str(tmp / "gpsd.sock"),
                 g_path],
                env=dict(os.environ, GPSD_SHM_KEY=hex(0x47700000 + g_port)),
                stdin=subprocess.DEVNULL, stdout=gpsd_log, stderr=subprocess.STDOUT,
            )
        )  # fmt: skip
        peers.append(Peer("gpsd", procs[-1], g_master, g_port))
        ours_log = (tmp / "markovgps.log").open("wb")
        procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "markovgps.daemon.commands.cli", "run", "--config",
                 str(our_config(tmp, o_port, o_path))],
                stdin=subprocess.DEVNULL, stdout=ours_log, stderr=subprocess.STDOUT,
            )
        )  # fmt: skip
        peers.append(Peer("ours", procs[-1], o_master, o_port))
        yield peers
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in procs:
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        for fd in fds:
            with contextlib.suppress(OSError):
                os.close(fd)


def _sigterm(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(128 + signum)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--epochs", type=int, default=600, help="epochs per phase (10 Hz)")
    parser.add_argument("--clients", type=int, default=10, help="clients in the second phase")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    signal.signal(signal.SIGTERM, _sigterm)
    gpsd = shutil.which("gpsd") or "/usr/sbin/gpsd"
    print(f"machine_nproc: {os.cpu_count()}")
    print(f"machine_cpu: {cpu_model()}")
    print(f"machine_load_1min: {os.getloadavg()[0]:.2f}")
    print(f"python_version: {platform.python_version()}")
    print(f"gpsd_version: {gpsd_version(gpsd)}")
    print(f"epochs_per_phase: {args.epochs}")
    with tempfile.TemporaryDirectory(prefix="markovgps-bench-") as tmp_name:
        tmp = Path(tmp_name)
        try:
            with peers_running(tmp) as peers:
                bench = Bench(peers, args.seed)
                deadline_s = time.monotonic() + START_TIMEOUT_S
                for p in peers:
                    bench.add_client(p, deadline_s)
                print(f"warmup_epochs: {bench.warm_up()}")
                one = phase(bench, args.epochs)
                for p in peers:
                    for _ in range(args.clients - 1):
                        bench.add_client(p, time.monotonic() + START_TIMEOUT_S)
                bench.run_epochs(SETTLE_EPOCHS)
                many = phase(bench, args.epochs)
                hwm_mb = {p.name: status_kb(p.proc.pid, "VmHWM") / 1024.0 for p in peers}
                for p in peers:
                    for c in p.clients:
                        c.sock.close()
        except (OSError, RuntimeError, ValueError) as exc:
            print(f"bench failed: {exc}", file=sys.stderr)
            for log_name in ("markovgps.log", "gpsd.log"):
                with contextlib.suppress(OSError):
                    text = (tmp / log_name).read_text(errors="replace")
                    print(f"--- {log_name} (tail)\n{text[-2000:]}", file=sys.stderr)
            return 1
    v1 = report("1c", one)
    vn = report(f"{args.clients}c", many)
    for name, value in hwm_mb.items():
        print(f"{name}_hwm_mb: {value:.1f}")
    print(f"ratio_hwm_ours_to_gpsd: {hwm_mb['ours'] / hwm_mb['gpsd']:.2f}")
    targets("1c", v1)
    targets(f"{args.clients}c", vn)
    print(
        f"target_memory_under_{MEMORY_TARGET_MB:.0f}_mb: "
        f"{'PASS' if hwm_mb['ours'] < MEMORY_TARGET_MB else 'FAIL'}"
        f" (ours VmHWM {hwm_mb['ours']:.1f} MB)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
