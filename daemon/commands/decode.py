"""``markovgps decode FILE``: a recording's epochs as gpsd TPV JSON, one object per line.

The file goes through the tracking layer without a filter
(:class:`markovgps.daemon.tracking.stream.FixStream`: the daemon's own framer and decoders).
Accepted inputs: a gpsd-style ``.log`` (``#`` header, then raw bytes; ``# Date:`` seeds the
date), one of our own recordings (:mod:`markovgps.drivers.recording`, replayed with its
receive times), or a plain capture of receiver bytes; any of them gzip-compressed (``.gz``),
read as it is. A file that gives no epoch at all is reported on stderr, with exit status 1.

The TPV reports what the receiver said and what follows from it exactly: time, mode, status,
lat, lon, altHAE/altMSL/geoidSep (the missing height from the other and the separation, as gpsd
computes it), speed, track, the magnetic variation the receiver gave (``magvar``, and
``magtrack`` from it), climb (velocity members when the receiver sent a vector). Where the
receiver sent GST, ``epx``/``epy``/``epv``/``eph``/``sep`` are its figures at 95 % (1.96 sigma
per axis, the 95 % circle and sphere of its covariance; gpsd prints DOP times a constant
instead). Members only gpsd's own models give (ep* from DOPs, ``ept``, ``eps``/``epc``, a geoid
or magnetic model) are left out. A GST object follows the TPV of an epoch with GST sigmas and
a SKY object each satellite view, in gpsd's order. With ``--counters`` the decoder's counters
are written to stderr at the end.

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

from markovgps.core.errors import MarkovGpsError
from markovgps.daemon.service import gpsd_json
from markovgps.daemon.tracking.fix import FixUncertainty, SmoothedFix
from markovgps.daemon.tracking.session import add_nav_argument, open_session
from markovgps.daemon.tracking.stream import FixStream
from markovgps.drivers.epoch import Epoch
from markovgps.drivers.sky import Sky

# TPV members that gpsd derives with its own models rather than reads from the receiver.
_MODEL_MEMBERS = ("ept", "eps", "epd", "epc")
_DOP_MEMBERS = ("eph", "epv", "sep", "epx", "epy")  # from the receiver's GST, else left out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "file", type=Path, help="gpsd .log, markovgps recording, raw capture or RINEX obs"
    )
    add_nav_argument(parser)
    parser.add_argument(
        "--date",
        type=date.fromisoformat,
        default=None,
        help="date hint yyyy-mm-dd (overrides the log's '# Date:' header)",
    )
    parser.add_argument(
        "--gps-week",
        type=int,
        default=None,
        metavar="N",
        help="GPS week of RT17 measurements until the stream's ephemerides give it "
        "(after --date; as the daemon's [device] gps_week)",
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
    """gpsd's TPV for ``epoch`` without the members only gpsd's models give (module docstring).

    A computed fix (one with ``position_cov_enu_m2``) has its ep* members from its covariance.
    """
    cov = epoch.position_cov_enu_m2
    sigmas = epoch.sigmas
    uncertainty: FixUncertainty | None = None
    if cov is not None:
        uncertainty = FixUncertainty(
            sigma_e_m=cov[0][0] ** 0.5,
            sigma_n_m=cov[1][1] ** 0.5,
            sigma_u_m=cov[2][2] ** 0.5,
            cov_en_m2=cov[0][1],
        )
    elif sigmas is not None:
        uncertainty = gpsd_json.uncertainty_from_sigmas(sigmas)
    tpv = gpsd_json.tpv_object(epoch, uncertainty=uncertainty)
    for name in _MODEL_MEMBERS if uncertainty is not None else _MODEL_MEMBERS + _DOP_MEMBERS:
        tpv.pop(name, None)
    if "lat" in tpv and "geoidSep" not in tpv and epoch.geoid_sep_m is not None:
        tpv["geoidSep"] = epoch.geoid_sep_m  # a 2-D fix's separation, as the receiver sent it
    return tpv


def run(args: argparse.Namespace) -> int:
    path: Path = args.file
    if not path.is_file():
        print(f"markovgps decode: {path}: no such file", file=sys.stderr)
        return 2
    if args.gps_week is not None and not 0 <= args.gps_week <= 9999:
        print(f"markovgps decode: --gps-week {args.gps_week}: need 0..9999", file=sys.stderr)
        return 2
    stream = FixStream(open_session(str(path), args.nav), gps_week=args.gps_week)
    stream.decoder.spp = "on" if args.spp else "off"
    try:
        stream.open()
    except MarkovGpsError as exc:
        print(f"markovgps decode: {exc}", file=sys.stderr)
        return 2
    if args.date is not None:  # the command line wins over the log's header
        stream.decoder.set_date_hint(args.date)
    out = sys.stdout
    epochs = 0
    for output in stream.run():
        if isinstance(output, SmoothedFix):
            epochs += 1
            _write(output.raw, out)
        elif isinstance(output, Sky):
            sky = gpsd_json.sky_object(output)
            if sky is not None:
                out.write(gpsd_json.dumps(sky) + "\n")
    if args.counters:
        print(stream.decoder_counters, file=sys.stderr)
        if args.spp:
            print(dict(stream.decoder.positioner.counters), file=sys.stderr)
    if epochs == 0:
        counters = stream.decoder_counters
        hint = ""
        if not args.spp and counters.frames.get("dcol"):
            hint = "; a Data Collector stream without position records: --spp computes them"
        print(f"markovgps decode: {path}: no epoch decoded ({counters}){hint}", file=sys.stderr)
        return 1
    return 0


def _write(epoch: Epoch, out: TextIO) -> None:
    write = out.write
    write(gpsd_json.dumps(tpv_as_received(epoch)) + "\n")
    if epoch.sigmas is not None:
        gst = gpsd_json.gst_object(epoch.sigmas, device=epoch.device, time_s=epoch.time_s)
        if gst is not None:
            write(gpsd_json.dumps(gst) + "\n")
