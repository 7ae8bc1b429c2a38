"""NMEA epoch assembly: cycle learning, emission timing, dates, order and missing sentences."""

from __future__ import annotations

import calendar
from datetime import date
from functools import reduce
from operator import xor

from markovgps.drivers.decoder import StreamDecoder
from markovgps.drivers.epoch import Epoch, FixMode, FixStatus
from markovgps.drivers.sky import Sky


def s(body: str) -> bytes:
    return f"${body}*{reduce(xor, body.encode(), 0):02X}\r\n".encode()


def gga(hhmmss: str, lat: str = "4807.038", quality: int = 1, sats: str = "08") -> bytes:
    return s(f"GPGGA,{hhmmss},{lat},N,01131.324,E,{quality},{sats},0.9,545.4,M,46.9,M,,")


def rmc(hhmmss: str, ddmmyy: str = "230394", mode: str = "A") -> bytes:
    return s(f"GPRMC,{hhmmss},A,4807.038,N,01131.324,E,022.4,084.4,{ddmmyy},003.1,W,{mode}")


GSA = s("GPGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1")
GST = s("GPGST,123519.00,1.5,2.0,1.0,45.0,1.2,0.9,2.2")


def utc(year: int, month: int, day: int, hh: int, mm: int, ss: float) -> float:
    return calendar.timegm((year, month, day, hh, mm, 0, 0, 0, 0)) + ss


def feed_each(decoder: StreamDecoder, sentences: list[bytes]) -> list[list[object]]:
    """The reports returned after each sentence."""
    return [decoder.feed(sentence) for sentence in sentences]


def epochs(reports: list[object]) -> list[Epoch]:
    return [r for r in reports if isinstance(r, Epoch)]


def test_epoch_is_emitted_at_the_learned_cycle_ender_not_at_the_next_cycle() -> None:
    decoder = StreamDecoder("t")
    cycle = [
        [gga("123519"), rmc("123519"), GSA],
        [gga("123520"), rmc("123520"), GSA],
        [gga("123521"), rmc("123521"), GSA],
    ]
    after = feed_each(decoder, [x for c in cycle for x in c])
    # cycle 1 has no learned ender yet: it is emitted when cycle 2 starts
    assert [len(epochs(r)) for r in after[:4]] == [0, 0, 0, 1]
    # from then on the GSA (last of the cycle) emits the epoch at once
    assert len(epochs(after[5])) == 1
    assert len(epochs(after[8])) == 1
    assert decoder.nmea.ender == "GPGSA"
    last = epochs(after[8])[0]
    assert last.time_s == utc(1994, 3, 23, 12, 35, 21)
    assert last.mode == FixMode.FIX_3D
    assert last.dops is not None and last.dops.pdop == 2.5
    assert decoder.flush() == []


def test_order_with_gsa_before_the_timed_sentences() -> None:
    # "GSA RMC GGA" repeated: untimed sentences are attributed to the most recent time tag
    # (most receivers send GSA/GSV after the position), so the learned ender is the GSA and
    # each epoch is complete when the next burst's GSA arrives. Times and positions are right.
    decoder = StreamDecoder("t")
    gsa_2d = s("GPGSA,A,2,04,05,09,,,,,,,,,,3.5,3.3,9.1")
    reports = []
    for k in range(1, 6):
        reports += decoder.feed(gsa_2d + rmc(f"00000{k}", "010120") + gga(f"00000{k}"))
    reports += decoder.flush()
    got = epochs(reports)
    assert [e.time_s for e in got] == [utc(2020, 1, 1, 0, 0, k) for k in range(1, 6)]
    assert all(e.lat_deg is not None and abs(e.lat_deg - 48.1173) < 1e-9 for e in got)
    assert decoder.nmea.ender == "GPGSA"


def test_date_only_in_zda_and_zda_carrying_the_next_second() -> None:
    decoder = StreamDecoder("t")
    reports = decoder.feed(
        gga("051133.000")
        + s("GPZDA,051134.000,04,07,2012,,")
        + gga("051134.000")
        + s("GPZDA,051135.000,04,07,2012,,")
        + gga("051135.000")
    )
    reports += decoder.flush()
    times = [e.time_s for e in epochs(reports)]
    assert times == [None, utc(2012, 7, 4, 5, 11, 34), utc(2012, 7, 4, 5, 11, 35)]


def test_two_digit_year_takes_the_century_of_the_date_comment() -> None:
    plain = StreamDecoder("t")
    got = epochs(plain.feed(rmc("120000", "010175")) + plain.flush())
    assert got[0].time_s == utc(2075, 1, 1, 12, 0, 0)  # gpsd's default century
    hinted = StreamDecoder("t")
    reports = hinted.feed(b"# Date: 1999-12-31\n" + rmc("120000", "010175")) + hinted.flush()
    assert epochs(reports)[0].time_s == utc(1975, 1, 1, 12, 0, 0)
    assert StreamDecoder("t", date(1999, 1, 1)).nmea.century == 1900


def test_date_carries_over_midnight() -> None:
    decoder = StreamDecoder("t")
    reports = decoder.feed(rmc("235959", "311299") + gga("235959") + gga("000000"))
    reports += decoder.flush()
    assert [e.time_s for e in epochs(reports)] == [
        utc(1999, 12, 31, 23, 59, 59),
        utc(2000, 1, 1, 0, 0, 0),
    ]


def test_a_cycle_missing_its_ender_is_emitted_by_the_next_cycle_or_flush() -> None:
    decoder = StreamDecoder("t")
    decoder.feed(gga("101010") + rmc("101010") + GSA + gga("101011") + rmc("101011") + GSA)
    assert decoder.nmea.ender == "GPGSA"
    assert epochs(decoder.feed(gga("101012") + rmc("101012"))) == []  # GSA lost
    late = epochs(decoder.feed(gga("101013")))
    assert [e.time_s for e in late] == [utc(1994, 3, 23, 10, 10, 12)]
    pending = epochs(decoder.flush())
    assert [e.time_s for e in pending] == [utc(1994, 3, 23, 10, 10, 13)]


def test_status_mode_and_sigmas() -> None:
    decoder = StreamDecoder("t")
    reports = decoder.feed(gga("123519", quality=4) + rmc("123519", mode="R") + GST)
    reports += decoder.flush()
    epoch = epochs(reports)[0]
    assert epoch.status == FixStatus.RTK_FIXED
    assert epoch.sigmas is not None
    assert (epoch.sigmas.rms_m, epoch.sigmas.alt_m) == (1.5, 2.2)
    assert epoch.alt_msl_m == 545.4 and epoch.geoid_sep_m == 46.9 and epoch.alt_hae_m is None
    assert epoch.speed_mps is not None and abs(epoch.speed_mps - 22.4 * 1852 / 3600) < 1e-12


def test_no_fix_epoch_has_no_position() -> None:
    decoder = StreamDecoder("t")
    invalid_rmc = s("GPRMC,123519,V,,,,,,,230394,,,N")
    reports = decoder.feed(gga("123519", quality=0, sats="00") + invalid_rmc) + decoder.flush()
    epoch = epochs(reports)[0]
    assert epoch.mode == FixMode.NO_FIX
    assert epoch.lat_deg is None and epoch.status == FixStatus.UNKNOWN


def test_gsv_group_gives_a_sky_with_used_flags() -> None:
    decoder = StreamDecoder("t")
    gsv1 = s("GPGSV,2,1,05,04,40,083,46,05,17,308,41,09,07,344,39,12,22,228,45")
    gsv2 = s("GPGSV,2,2,05,30,10,010,")
    reports = decoder.feed(gga("123519") + GSA + gsv1 + gsv2) + decoder.flush()
    skies = [r for r in reports if isinstance(r, Sky)]
    assert len(skies) == 1
    used = {sat.prn for sat in skies[0].satellites if sat.used}
    assert used == {4, 5, 9, 12}
    assert [sat.prn for sat in skies[0].satellites] == [4, 5, 9, 12, 30]
    assert skies[0].satellites[4].snr_dbhz is None


def test_time_going_back_starts_a_new_cycle() -> None:
    decoder = StreamDecoder("t")
    stream = b"".join(rmc(f"1941{k:02d}", "160906") for k in (20, 21, 22, 23, 24, 11, 12))
    got = epochs(decoder.feed(stream) + decoder.flush())
    assert [e.time_s for e in got][-2:] == [utc(2006, 9, 16, 19, 41, k) for k in (11, 12)]
    assert len(got) == 7


def test_a_timeout_flush_keeps_a_partial_sentence() -> None:
    decoder = StreamDecoder("t")
    stream = gga("101010") + rmc("101010")
    decoder.feed(stream[:-10])
    timed_out = epochs(decoder.flush(end_of_stream=False))
    assert [e.time_s for e in timed_out] == [None]  # GGA alone: no date yet
    rest = epochs(decoder.feed(stream[-10:]) + decoder.flush())
    assert len(rest) == 0 and decoder.counters.late_sentences == 1  # RMC came too late
    assert decoder.counters.bytes_discarded == 0
