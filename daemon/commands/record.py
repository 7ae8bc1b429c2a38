"""``markovgps record DEVICE_URI --out FILE``: record a receiver's raw bytes for replay.

Writes our recording format (see :mod:`markovgps.drivers.recording`): every chunk with its
receive time, flushed as it arrives, so a crash loses at most the last chunk. Live devices
are reopened when they disappear, re-sending ``--setup`` bytes. SIGINT or SIGTERM stops the
recording cleanly (the file is flushed and synced); a finite source (``replay:``) stops at its
end. Replay the result with ``replay:FILE``.
"""

from __future__ import annotations

import argparse
import logging
import signal
import threading
import time
from types import FrameType

from markovgps.core.errors import DeviceError, EndOfSourceError, MarkovGpsError
from markovgps.drivers.recording import Recorder, RecordingTee
from markovgps.drivers.sources import EpochSource, open_source

log = logging.getLogger(__name__)

READ_TIMEOUT_S = 0.2
_SIZE_UNITS = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30}


def _size(text: str) -> int:
    unit = text[-1:].upper() if text[-1:].isalpha() else ""
    try:
        value = int(float(text[: len(text) - len(unit)]) * _SIZE_UNITS[unit])
    except (KeyError, ValueError):
        raise argparse.ArgumentTypeError(f"bad size {text!r} (e.g. 1048576, 64M)") from None
    if value <= 0:
        raise argparse.ArgumentTypeError("size must be positive")
    return value


def _hex_bytes(text: str) -> bytes:
    try:
        return bytes.fromhex(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad hex bytes {text!r}") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("device", metavar="DEVICE_URI", help="e.g. serial:/dev/ttyUSB0?baud=9600")
    parser.add_argument("--out", required=True, help="recording file (never overwritten)")
    parser.add_argument(
        "--max-bytes",
        type=_size,
        default=None,
        help="rotate to a new file before this size (e.g. 64M); files become STEM.0000.EXT, ...",
    )
    parser.add_argument(
        "--max-seconds",
        type=float,
        default=None,
        help="rotate to a new file after this many seconds of recorded time",
    )
    parser.add_argument(
        "--setup",
        type=_hex_bytes,
        action="append",
        default=[],
        metavar="HEX",
        help="bytes (hex) to send the receiver after every open; repeatable",
    )
    parser.add_argument(
        "--duration", type=float, default=None, help="stop after this many seconds (wall clock)"
    )


def run(args: argparse.Namespace) -> int:
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        del frame
        log.info("signal %d: stopping", signum)
        stop.set()

    def on_state(active: bool, path: str) -> None:
        log.info("%s %s", path, "activated" if active else "deactivated")

    try:
        source = open_source(args.device, setup=args.setup, on_state=on_state)
        if isinstance(source, EpochSource):
            log.error("%s delivers decoded epochs, not receiver bytes: nothing to record", source)
            return 2
        recorder = Recorder(args.out, args.device, source.live, args.max_bytes, args.max_seconds)
        tee = RecordingTee(source, recorder)
    except (MarkovGpsError, OSError) as err:
        log.error("%s", err)
        return 2
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    end_s = None if args.duration is None else time.monotonic() + args.duration
    status = 0
    try:
        tee.open()
        while not stop.is_set() and (end_s is None or time.monotonic() < end_s):
            tee.read(READ_TIMEOUT_S)
    except EndOfSourceError:
        pass
    except (DeviceError, OSError) as err:  # OSError: the disk, or a rotated file existing
        log.error("%s", err)
        status = 1
    finally:
        tee.close()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    log.info(
        "recorded %d chunks, %d bytes to %s",
        recorder.chunks,
        recorder.data_bytes,
        ", ".join(str(p) for p in recorder.files),
    )
    return status
