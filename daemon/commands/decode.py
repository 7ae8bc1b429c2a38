"""``markovgps decode FILE``: a recording's epochs as gpsd TPV JSON, one object per line.

The file goes through the daemon's own framer and decoders
(:class:`markovgps.drivers.decoder.StreamDecoder`), unfiltered. Accepted inputs: a
gpsd-style ``.log`` (``#`` header, then raw bytes; ``# Date:`` seeds the date), one of our
own recordings (:mod:`markovgps.drivers.recording`, replayed with its receive times), or a
plain capture of receiver bytes.

The TPV reports what the receiver said: time, mode, status, lat, lon, altHAE/altMSL/geoidSep
as given, speed, track, climb (velocity members when the receiver sent a vector). Members
gpsd computes itself (``eph``/``epv``/``sep`` from DOP times a constant, ``ept``, magnetic
track, a geoid model, HAE from MSL) are left out. An epoch with GST sigmas is followed by a
GST object. With ``--counters`` the decoder's counters are written to stderr at the end.
"""

from __future__ import annotations

import argparse
import sys
from datetime import date
from pathlib import Path
from typing import TextIO

from markovgps.daemon.service import gpsd_json
from markovgps.drivers.decoder import StreamDecoder, read_session_file
from markovgps.drivers.epoch import Epoch

# TPV members that gpsd derives with its own models rather than reads from the receiver.
_DERIVED_MEMBERS = ("ept", "eph", "epv", "sep", "epx", "epy", "eps", "epd", "epc")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="gpsd .log, markovgps recording or raw capture")
    parser.add_argument(
        "--date",
        type=date.fromisoformat,
        default=None,
        help="date hint yyyy-mm-dd (overrides the log's '# Date:' header)",
    )
    parser.add_argument(
        "--counters", action="store_true", help="write the decoder's counters to stderr"
    )


def tpv_as_received(epoch: Epoch) -> dict[str, object]:
    """gpsd's TPV for ``epoch`` without the members gpsd derives itself."""
    tpv = gpsd_json.tpv_object(epoch)
    for name in _DERIVED_MEMBERS:
        tpv.pop(name, None)
    if "lat" in tpv:
        tpv["altHAE"] = epoch.alt_hae_m
        tpv["altMSL"] = epoch.alt_msl_m
        tpv["alt"] = epoch.alt_msl_m if epoch.alt_msl_m is not None else epoch.alt_hae_m
        if "geoidSep" in tpv or epoch.geoid_sep_m is not None:
            tpv["geoidSep"] = epoch.geoid_sep_m
    return tpv


def run(args: argparse.Namespace) -> int:
    path: Path = args.file
    try:
        date_hint, chunks = read_session_file(path)
    except OSError as exc:
        print(f"markovgps decode: {path}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    if args.date is not None:
        date_hint = args.date
    decoder = StreamDecoder(str(path), date_hint)
    out = sys.stdout
    for data, rx_time_s in chunks:
        _write(decoder.feed(data, rx_time_s), out)
    _write(decoder.flush(), out)
    if args.counters:
        print(decoder.counters, file=sys.stderr)
    return 0


def _write(reports: list[object], out: TextIO) -> None:
    write = out.write
    for report in reports:
        if not isinstance(report, Epoch):
            continue
        write(gpsd_json.dumps(tpv_as_received(report)) + "\n")
        if report.sigmas is not None:
            gst = gpsd_json.gst_object(report.sigmas, device=report.device, time_s=report.time_s)
            if gst is not None:
                write(gpsd_json.dumps(gst) + "\n")
