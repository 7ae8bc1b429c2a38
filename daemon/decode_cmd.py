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

``--spp`` computes positions from a Data Collector stream's raw measurements (RT17 record 17
with the stream's 0x55 ephemerides and ION, :mod:`markovgps.drivers.positioning`): one TPV per
computed epoch, whose ``epx``/``epy``/``epv``/``eph`` come from the solution's covariance,
then a SKY of the satellites used. Without ``--spp`` nothing is computed.
"""

from __future__ import annotations

import argparse
import sys
from datetime import date
from pathlib import Path
from typing import TextIO

from markovgps.drivers.decoder import StreamDecoder, read_session_file
from markovgps.drivers.epoch import Epoch
from markovgps.drivers.sky import Sky

from . import gpsd_json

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
    parser.add_argument(
        "--spp",
        action="store_true",
        help="compute positions from raw measurements (Trimble RT17 with its ephemerides)",
    )


def tpv_as_received(epoch: Epoch) -> dict[str, object]:
    """gpsd's TPV for ``epoch`` without the members gpsd derives itself.

    A computed fix (one with ``position_cov_enu_m2``) keeps ep* members from its covariance.
    """
    cov = epoch.position_cov_enu_m2
    if cov is not None:
        uncertainty = gpsd_json.FixUncertainty(
            sigma_e_m=cov[0][0] ** 0.5,
            sigma_n_m=cov[1][1] ** 0.5,
            sigma_u_m=cov[2][2] ** 0.5,
            cov_en_m2=cov[0][1],
        )
        tpv = gpsd_json.tpv_object(epoch, uncertainty=uncertainty)
        tpv.pop("ept", None)
        tpv["altHAE"] = epoch.alt_hae_m
        return tpv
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
    decoder = StreamDecoder(str(path), date_hint, spp="on" if args.spp else "off")
    out = sys.stdout
    for data, rx_time_s in chunks:
        _write(decoder.feed(data, rx_time_s), out)
    _write(decoder.flush(), out)
    if args.counters:
        print(decoder.counters, file=sys.stderr)
        if args.spp:
            print(dict(decoder.positioner.counters), file=sys.stderr)
    return 0


def _write(reports: list[object], out: TextIO) -> None:
    write = out.write
    for report in reports:
        if isinstance(report, Sky) and report.protocol == "rt17-spp":
            sky = gpsd_json.sky_object(report)
            if sky is not None:
                write(gpsd_json.dumps(sky) + "\n")
            continue
        if not isinstance(report, Epoch):
            continue
        write(gpsd_json.dumps(tpv_as_received(report)) + "\n")
        if report.sigmas is not None:
            gst = gpsd_json.gst_object(report.sigmas, device=report.device, time_s=report.time_s)
            if gst is not None:
                write(gpsd_json.dumps(gst) + "\n")
