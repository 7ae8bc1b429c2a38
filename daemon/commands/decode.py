"""``markovgps decode FILE``: a recording's epochs as gpsd TPV JSON, one object per line.

The file goes through the tracking layer without a filter
(:class:`markovgps.daemon.tracking.stream.FixStream`: the daemon's own framer and decoders).
Accepted inputs: a gpsd-style ``.log`` (``#`` header, then raw bytes; ``# Date:`` seeds the
date), one of our own recordings (:mod:`markovgps.drivers.recording`, replayed with its
receive times), or a plain capture of receiver bytes.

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

from markovgps.core.errors import MarkovGpsError
from markovgps.daemon.service import gpsd_json
from markovgps.daemon.tracking.fix import SmoothedFix
from markovgps.daemon.tracking.session import open_session
from markovgps.daemon.tracking.stream import FixStream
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
    if not path.is_file():
        print(f"markovgps decode: {path}: no such file", file=sys.stderr)
        return 2
    stream = FixStream(open_session(str(path)))
    try:
        stream.open()
    except MarkovGpsError as exc:
        print(f"markovgps decode: {exc}", file=sys.stderr)
        return 2
    if args.date is not None:  # the command line wins over the log's header
        stream.decoder.set_date_hint(args.date)
    out = sys.stdout
    for output in stream.run():
        if isinstance(output, SmoothedFix):
            _write(output.raw, out)
    if args.counters:
        print(stream.decoder_counters, file=sys.stderr)
    return 0


def _write(epoch: Epoch, out: TextIO) -> None:
    write = out.write
    write(gpsd_json.dumps(tpv_as_received(epoch)) + "\n")
    if epoch.sigmas is not None:
        gst = gpsd_json.gst_object(epoch.sigmas, device=epoch.device, time_s=epoch.time_s)
        if gst is not None:
            write(gpsd_json.dumps(gst) + "\n")
