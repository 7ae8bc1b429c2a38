"""Independent check of the DCOL/RT17 encoder and decoder against RTKLIB's convbin.

A stream is encoded with known values, converted by ``convbin -r rt17`` (Debian
rtklib 2.4.3 b34), and the RINEX 3 it writes is compared with the values we
encoded (to RINEX's printed precision) and with what our decoder reads back
from the same bytes. Adjustments, each from RTKLIB's behaviour (reference:
tomojitakasu/RTKLIB ``src/rcv/rt17.c``, ``decode_type_17`` /
``decode_gps_ephemeris`` / ``decode_ion_utc_data``):

* carrier phase: RTKLIB negates Trimble's phase (``L = -R8(p)``), so RINEX
  L1C/L2W = -(record 17 phase);
* L2 range: the record holds L2 - L1 as f32, RTKLIB adds it to L1 (so do we);
  Doppler (f32 in the concise format) keeps its sign;
* observation codes: FLAGS2 bit 0 clear -> C1C; bit 2 (encrypted) -> C2W/L2W;
  encrypted L2 sets RINEX LLI bit 2 (RINEX 2's "under AS");
* LLI bit 0: FLAGS1 bit 1/2 (cycle slip); convbin also sets it at a satellite's
  first epoch in the file, so the first epoch is not compared;
* squared L2 (FLAGS1 bit 5 clear): RTKLIB drops L2 (no L2 in RINEX); our
  decoder keeps the phase with ``l2_squared=True``;
* ephemeris: RTKLIB multiplies by its SC2RAD (pi to 14 digits, below RINEX's
  12-digit print); URA index -> the ICD nominal accuracy (2^(1+N/2) m, N <= 6);
  fit interval 4 h when the fit flag is clear;
* health: RTKLIB masks the ephemeris flags with ``(flags >> 4) & 127``, seven
  bits that overlap its own fit-flag bit 10. With the fit flag set RINEX shows
  health + 64. ICD-GPS-200 health is 6 bits, so our decoder (bits 4-9) is
  right and RTKLIB's mask is a bug; our RINEX reader keeps the 6 health bits,
  so it reads back the health we sent (checked below);
* ION/UTC: RINEX header GPSA/GPSB (4 printed digits), GPUT A0, A1, tot and
  RTKLIB's *current* week (not WNt), LEAP SECONDS = int(delta_t_ls);
* week: taken from a GSOF 16 record at the start of the stream. (convbin's
  ``-ro -WEEK=n`` put observations in week n+1 in our runs, e.g. -WEEK=2100 with
  TOW 93600 s gave 2020-04-13 02:00, which is week 2101; GSOF 16 gave the right
  week, so the test uses GSOF 16.)
"""

from __future__ import annotations

import dataclasses
import math
import struct
import subprocess
from pathlib import Path

from conftest import require_program
from dcol_encode import (
    encode_gps_ephemeris,
    encode_ion_utc,
    encode_packet,
    encode_record17,
    genout_frames,
    gsof_current_time,
    rawdata_frames,
)

from markovgps.core.gnss.types import GpsEphemeris, IonUtc
from markovgps.drivers.dcol import DcolDecoder, split_frames
from markovgps.drivers.gsof import GsofCurrentTime
from markovgps.drivers.rinex.nav import read_nav
from markovgps.drivers.rinex.obs import ObsReader, RawObsEpoch
from markovgps.drivers.trimble_records import (
    RawMeasurementEpoch,
    SvMeasurement,
)

WEEK = 2100
OBS_HALF_UNIT = 0.0005  # RINEX observations are printed F14.3
NAV_REL = 5e-13  # RTKLIB prints ephemerides %19.12E: half a unit of the 12th decimal
ION_REL = 5e-5  # GPSA/GPSB: %12.4E
UTC_REL = 5e-10  # GPUT A0 %17.10E, A1 %16.9E


def _printed(value: float, expected: float, rel: float) -> bool:
    """True when ``expected`` rounds to the printed ``value`` (relative print precision)."""
    return abs(value - expected) <= rel * abs(expected) + 1e-12 * abs(expected) + 1e-300


def read_obs(path: Path) -> list[RawObsEpoch]:
    with ObsReader(path) as reader:
        return list(reader.raw_epochs())


TOW0_MS = 93_600_000.0
L1_VALID, L1_PHASE, L2_LOADED, L2_RANGE, L1_SLIP = 0x40, 0x10, 0x01, 0x20, 0x02
FULL = L1_VALID | L1_PHASE | L2_LOADED | L2_RANGE
ENCRYPTED_P = 0x06  # FLAGS2: L2 P code, encrypted; L1 C/A


def _sv(prn: int, k: int, flags1: int = FULL) -> SvMeasurement:
    """Satellite ``prn`` at epoch ``k``: hand-chosen values (f32 fields exact in binary)."""
    base_m = 20_000_000.0 + 123_456.789 * prn + 250.125 * k
    return SvMeasurement(
        prn=prn,
        flags1=flags1,
        flags2=ENCRYPTED_P,
        elevation_deg=10 + prn,
        azimuth_deg=-170 + 11 * prn,
        l1_snr_db=30.0 + prn + 0.25 * k,
        l1_pseudorange_m=base_m,
        l1_phase_cycles=-(base_m / 0.190293672798 + 1000.5 * prn + 0.125 * k),
        l1_doppler_hz=-3021.125 + 100.5 * prn + 0.25 * k,
        l2_snr_db=20.0 + prn + 0.5 * k if flags1 & L2_LOADED else None,
        l2_phase_cycles=-(base_m / 0.244210213425 + 7.75 * prn) if flags1 & L2_LOADED else None,
        l2_pseudorange_m=base_m + 2.5 + 0.125 * prn if flags1 & L2_RANGE else None,
        l2_doppler_hz=-2354.125 + 78.25 * prn if flags1 & L2_LOADED else None,
        iode=40 + prn,
        l1_slip_count=k,
        l2_slip_count=2 * k,
    )


def _epochs() -> list[list[SvMeasurement]]:
    out = []
    for k in range(3):
        svs = [_sv(5, k), _sv(12, k), _sv(29, k)]
        if k == 1:  # a cycle slip on PRN 12 at the second epoch
            svs[1] = dataclasses.replace(svs[1], flags1=FULL | L1_SLIP)
        out.append(svs)
    return out


EPH_5 = GpsEphemeris(
    prn=5, week=WEEK, iodc=45, iode=45, tow_s=86_370, toc_s=93_600, toe_s=93_600,
    tgd_s=-1.1641532183e-08, af2_s_per_s2=0.0, af1_s_per_s=-1.0231815395e-11,
    af0_s=-2.3304950446e-05, crs_m=-4.28125, delta_n_rad_per_s=4.8001999598e-09,
    m0_rad=1.2156432112, cuc_rad=-2.2035092115e-07, eccentricity=1.2301111221e-02,
    cus_rad=8.1025063992e-06, sqrt_a_sqrt_m=5153.7045593, cic_rad=1.1175870895e-07,
    omega0_rad=-2.1006521223, cis_rad=-3.3527612686e-08, i0_rad=0.96112345678,
    crc_m=219.53125, omega_rad=0.70213232123, omega_dot_rad_per_s=-8.0289053398e-09,
    idot_rad_per_s=2.1429463922e-10, flags=(3 << 4) | (1 << 1) | (5 << 11),
)  # fmt: skip
EPH_12 = dataclasses.replace(  # fit flag set: shows RTKLIB's health mask
    EPH_5, prn=12, iodc=250, iode=250, m0_rad=-2.9876543211, flags=(1 << 10) | (2 << 1) | (2 << 11)
)
ION = IonUtc(
    alpha=(1.118e-08, 7.451e-09, -5.960e-08, -5.960e-08),
    beta=(9.011e04, 0.0, -1.966e05, -6.554e04),
    a0_s=-9.313225746e-10, a1_s_per_s=-8.881784197e-15, tot_s=405_504.0,
    delta_t_ls_s=18.0, delta_t_lsf_s=18.0, ion_time_s=0.0, wn_t=52, wn_lsf=137, dn=7,
)  # fmt: skip


def _stream(concise: bool, enhanced: bool) -> bytes:
    out = b"".join(genout_frames(gsof_current_time(GsofCurrentTime(93_599_000, WEEK, 18, 3)), 7))
    out += encode_packet(0x55, encode_gps_ephemeris(EPH_5))
    out += encode_packet(0x55, encode_gps_ephemeris(EPH_12))
    out += encode_packet(0x55, encode_ion_utc(ION))
    rif = (1 if concise else 0) | (2 if enhanced else 0)
    for k, svs in enumerate(_epochs()):
        payload = encode_record17(
            TOW0_MS + 1000.0 * k, 0.0, svs, concise=concise, enhanced=enhanced
        )
        for frame in rawdata_frames(0, payload, reply=k, rif=rif, page_bytes=100):
            out += frame
    return out


def _convbin(tmp_path: Path, stream: bytes) -> tuple[Path, Path]:
    convbin = require_program("convbin")
    src = tmp_path / "stream.rt17"
    src.write_bytes(stream)
    obs, nav = tmp_path / "out.obs", tmp_path / "out.nav"
    subprocess.run(
        [convbin, "-r", "rt17", "-od", "-os", "-oi", "-ot", "-ol", "-o", str(obs), "-n", str(nav),
         str(src)],
        check=True, capture_output=True, timeout=30,
    )  # fmt: skip
    return obs, nav


def _decoded(stream: bytes) -> list[object]:
    frames, skipped = split_frames(stream)
    assert skipped == 0
    decoder = DcolDecoder("test")
    out: list[object] = []
    for status, kind, data in frames:
        out += decoder.feed(status, kind, data, None)
    assert decoder.counters.unparsed == 0
    return out


def _check_obs(
    rinex: list[RawObsEpoch], decoded: list[RawMeasurementEpoch], l2_doppler: bool
) -> None:
    encoded = _epochs()
    assert len(rinex) == len(decoded) == len(encoded)
    for k, (rx, ours, svs) in enumerate(zip(rinex, decoded, encoded, strict=True)):
        assert (rx.gps_week, rx.tow_s) == (WEEK, (TOW0_MS + 1000.0 * k) / 1000.0)
        assert (ours.gps_week, ours.receive_tow_s) == (rx.gps_week, rx.tow_s)
        assert set(rx.satellites) == {f"G{sv.prn:02d}" for sv in svs}
        for sv, mine in zip(svs, ours.measurements, strict=True):
            obs = rx.satellites[f"G{sv.prn:02d}"]
            assert sv.l1_pseudorange_m is not None and sv.l2_pseudorange_m is not None
            assert sv.l1_phase_cycles is not None and sv.l2_phase_cycles is not None
            assert sv.l1_doppler_hz is not None
            delta_m = sv.l2_pseudorange_m - sv.l1_pseudorange_m
            f32_delta = struct.unpack(">f", struct.pack(">f", delta_m))[0]
            expected = {
                "C1C": sv.l1_pseudorange_m,
                "L1C": -sv.l1_phase_cycles,
                "D1C": sv.l1_doppler_hz,
                "S1C": sv.l1_snr_db,
                "C2W": sv.l1_pseudorange_m + f32_delta,
                "L2W": -sv.l2_phase_cycles,
                "S2W": sv.l2_snr_db,
            }
            if l2_doppler:
                expected["D2W"] = sv.l2_doppler_hz
            assert set(obs) == set(expected)
            for kind, value in expected.items():
                assert value is not None
                assert abs(obs[kind].value - value) <= OBS_HALF_UNIT, (k, sv.prn, kind, value)
            ours_values = {
                "C1C": mine.l1_pseudorange_m,
                "L1C": mine.l1_phase_rinex_cycles,
                "D1C": mine.l1_doppler_hz,
                "S1C": mine.l1_snr_db,
                "C2W": mine.l2_pseudorange_m,
                "L2W": mine.l2_phase_rinex_cycles,
                "S2W": mine.l2_snr_db,
                "D2W": mine.l2_doppler_hz,
            }
            for kind in expected:
                value = ours_values[kind]
                assert value is not None and abs(obs[kind].value - value) <= OBS_HALF_UNIT
            if k > 0:  # convbin flags every satellite's first epoch as a slip
                assert (obs["L1C"].lli or 0) & 1 == bool(sv.flags1 & L1_SLIP)
            assert (obs["L2W"].lli or 0) & 4 == 4  # encrypted L2
            assert mine.l1_cycle_slip == bool(sv.flags1 & L1_SLIP) and mine.l2_encrypted


def _check_nav(nav_path: Path) -> None:
    nav = read_nav(nav_path)
    read = {e.prn: e for e in nav.ephemerides}
    assert sorted(read) == [5, 12]
    for eph in (EPH_5, EPH_12):
        got = read[eph.prn]
        assert got.toc_s == 93_600 and got.week == WEEK  # toc: week 2100 + 93600 s
        for field in ("af0_s", "af1_s_per_s", "af2_s_per_s2", "crs_m", "delta_n_rad_per_s",
                      "m0_rad", "cuc_rad", "eccentricity", "cus_rad", "sqrt_a_sqrt_m", "cic_rad",
                      "omega0_rad", "cis_rad", "i0_rad", "crc_m", "omega_rad",
                      "omega_dot_rad_per_s", "idot_rad_per_s", "tgd_s"):  # fmt: skip
            assert _printed(getattr(got, field), getattr(eph, field), NAV_REL), (eph.prn, field)
        assert (got.iode, got.iodc, got.toe_s, got.tow_s) == (eph.iode, eph.iodc, eph.toe_s,
                                                              eph.tow_s)  # fmt: skip
        assert (got.l2_codes, got.l2_p_data_flag) == (eph.l2_codes, eph.l2_p_data_flag)
        # RINEX prints the nominal URA in metres (e.g. 11.3 for N=5): the index comes back
        assert got.ura_index == eph.ura_index
        # RTKLIB writes health + 64 with the fit flag set (its 7-bit mask); 6 bits come back
        assert got.health == eph.health
        if not eph.fit_interval_flag:
            assert got.fit_interval_flag == 0
    ion = nav.ion_utc
    assert ion is not None
    assert all(_printed(p, a, ION_REL) for p, a in zip(ion.alpha, ION.alpha, strict=True))
    assert all(_printed(p, b, ION_REL) for p, b in zip(ion.beta, ION.beta, strict=True))
    assert _printed(ion.a0_s, ION.a0_s, UTC_REL) and _printed(
        ion.a1_s_per_s, ION.a1_s_per_s, UTC_REL
    )
    assert (ion.tot_s, ion.wn_t) == (ION.tot_s, WEEK % 256)  # RTKLIB's current week, as 8 bits
    assert nav.leap_seconds == int(ION.delta_t_ls_s)


def test_concise_stream_matches_convbin(tmp_path: Path) -> None:
    stream = _stream(concise=True, enhanced=False)
    obs, nav = _convbin(tmp_path, stream)
    decoded = _decoded(stream)
    ours = [x for x in decoded if isinstance(x, RawMeasurementEpoch)]
    _check_obs(read_obs(obs), ours, l2_doppler=False)
    _check_nav(nav)
    ephs = [x for x in decoded if isinstance(x, GpsEphemeris)]
    assert [e.prn for e in ephs] == [5, 12]
    for mine, sent in zip(ephs, (EPH_5, EPH_12), strict=True):
        for name in ("m0_rad", "cuc_rad", "cus_rad", "cic_rad", "cis_rad", "omega0_rad"):
            assert math.isclose(getattr(mine, name), getattr(sent, name), rel_tol=1e-15)
    assert EPH_12.health == 0 and ephs[1].health == 0 and ephs[1].fit_interval_flag == 1
    assert [x for x in decoded if isinstance(x, IonUtc)] == [ION]


def test_expanded_enhanced_stream_matches_convbin(tmp_path: Path) -> None:
    stream = _stream(concise=False, enhanced=True)
    obs, _nav = _convbin(tmp_path, stream)
    ours = [x for x in _decoded(stream) if isinstance(x, RawMeasurementEpoch)]
    _check_obs(read_obs(obs), ours, l2_doppler=True)
    assert ours[2].measurements[0].iode == 45 and ours[2].measurements[0].l2_slip_count == 4


def test_squared_l2_is_dropped_by_rtklib_and_kept_by_us(tmp_path: Path) -> None:
    squared = L1_VALID | L1_PHASE | L2_LOADED  # bit 5 clear: squared L2, no L2 range
    svs = [_sv(7, 0, flags1=squared)]
    stream = b"".join(genout_frames(gsof_current_time(GsofCurrentTime(93_599_000, WEEK, 18, 3)), 1))
    stream += b"".join(rawdata_frames(0, encode_record17(TOW0_MS, 0.0, svs), reply=0, rif=1))
    obs, _nav = _convbin(tmp_path, stream)
    rinex = read_obs(obs)
    assert set(rinex[0].satellites["G07"]) == {"C1C", "L1C", "D1C", "S1C"}
    (epoch,) = [x for x in _decoded(stream) if isinstance(x, RawMeasurementEpoch)]
    mine = epoch.measurements[0]
    assert mine.l2_squared and mine.l2_pseudorange_m is None
    assert mine.l2_phase_cycles == svs[0].l2_phase_cycles and mine.l2_phase_rinex_cycles is None
