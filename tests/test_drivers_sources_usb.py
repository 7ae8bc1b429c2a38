"""The USB (pyusb, FTDI vendor mode) source against a fake pyusb backend.

No USB device exists on a build machine, so :class:`FakeFtdiBackend` is the one fake in the
driver tests: a ``usb.backend.IBackend`` that enumerates a Trimble 099e:0121 FT232BM cable
(descriptors as in its public lsusb dump: one vendor-class interface, bulk 0x81 IN / 0x02
OUT, 64-byte packets), serves recorded receiver bytes from a gpsd test log packetised the
way the chip does (two modem-status bytes at the start of every 64-byte packet, status-only
packets when idle), records the control transfers it receives, and can time out, vanish
(ENODEV, libusb -4) and come back.
"""

from __future__ import annotations

import errno
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import usb.backend
import usb.core

from markovgps.core.errors import DeviceError
from markovgps.drivers.sources import Backoff, ReconnectingSource, ftdi, open_source
from markovgps.drivers.sources.uri import LineSettings, UsbSettings
from markovgps.drivers.sources.usbftdi import UsbFtdiSource

PACKET_BYTES = 64
STATUS = b"\x01\x60"  # modem status: CTS-ish bits, THRE|TEMT: what an idle FT232BM sends


@dataclass
class Desc:
    """A descriptor: attribute bag, as pyusb's backends return."""

    fields: dict[str, Any] = field(default_factory=dict)

    def __getattr__(self, name: str) -> Any:
        try:
            return self.fields[name]
        except KeyError:
            raise AttributeError(name) from None


def _device_desc(vendor: int, product: int) -> Desc:
    return Desc({
        "bLength": 18, "bDescriptorType": 1, "bcdUSB": 0x0110, "bDeviceClass": 0,
        "bDeviceSubClass": 0, "bDeviceProtocol": 0, "bMaxPacketSize0": 8,
        "idVendor": vendor, "idProduct": product, "bcdDevice": 0x0400, "iManufacturer": 1,
        "iProduct": 2, "iSerialNumber": 3, "bNumConfigurations": 1, "address": 5, "bus": 1,
        "port_number": 2, "port_numbers": (2,), "speed": 2,
    })  # fmt: skip


class FakeFtdiBackend(usb.backend.IBackend):  # type: ignore[misc]
    """See the module docstring. ``script`` holds what bulk reads return, in order."""

    def __init__(self, interface_class: int = 0xFF, serial_number: str = "TRM001") -> None:
        super().__init__()
        self.interface_class = interface_class
        self.strings = {1: "FTDI", 2: "USB <-> Serial Cable", 3: serial_number}
        self.plugged = True
        self.generation = 0  # bumped on every replug: a handle from before is dead
        self.configuration = 0
        self.kernel_driver = True  # ftdi_sio bound (e.g. via new_id)
        self.detaches = 0
        self.claimed: set[int] = set()
        self.controls: list[tuple[int, int, int, int]] = []
        self.written = bytearray()
        self.script: deque[tuple[str, bytes]] = deque()

    # --- the device as enumerated --------------------------------------------------------
    def enumerate_devices(self) -> Any:
        return [self.generation] if self.plugged else []

    def get_device_descriptor(self, dev: Any) -> Desc:
        return _device_desc(0x099E, 0x0121)

    def get_configuration_descriptor(self, dev: Any, config: int) -> Desc:
        return Desc({
            "bLength": 9, "bDescriptorType": 2, "wTotalLength": 32, "bNumInterfaces": 1,
            "bConfigurationValue": 1, "iConfiguration": 0, "bmAttributes": 0x80,
            "bMaxPower": 45, "extra_descriptors": [],
        })  # fmt: skip

    def get_interface_descriptor(self, dev: Any, intf: int, alt: int, config: int) -> Desc:
        if intf != 0 or alt != 0:
            raise IndexError(intf)
        return Desc({
            "bLength": 9, "bDescriptorType": 4, "bInterfaceNumber": 0, "bAlternateSetting": 0,
            "bNumEndpoints": 2, "bInterfaceClass": self.interface_class,
            "bInterfaceSubClass": 0xFF, "bInterfaceProtocol": 0xFF, "iInterface": 2,
            "extra_descriptors": [],
        })  # fmt: skip

    def get_endpoint_descriptor(self, dev: Any, ep: int, intf: int, alt: int, config: int) -> Desc:
        address = (0x81, 0x02)[ep]
        return Desc({
            "bLength": 7, "bDescriptorType": 5, "bEndpointAddress": address, "bmAttributes": 2,
            "wMaxPacketSize": PACKET_BYTES, "bInterval": 0, "bRefresh": 0,
            "bSynchAddress": 0, "extra_descriptors": [],
        })  # fmt: skip

    # --- handles and configuration -------------------------------------------------------
    def _check(self, handle: Any) -> None:
        if not self.plugged or handle != self.generation:
            raise usb.core.USBError("No such device", -4, errno.ENODEV)

    def open_device(self, dev: Any) -> Any:
        self._check(dev)
        return dev

    def close_device(self, dev_handle: Any) -> None:
        pass

    def set_configuration(self, dev_handle: Any, config_value: int) -> None:
        self._check(dev_handle)
        self.configuration = config_value

    def get_configuration(self, dev_handle: Any) -> int:
        self._check(dev_handle)
        return self.configuration

    def claim_interface(self, dev_handle: Any, intf: int) -> None:
        self._check(dev_handle)
        assert not self.kernel_driver, "claimed while the kernel driver is bound"
        self.claimed.add(intf)

    def release_interface(self, dev_handle: Any, intf: int) -> None:
        self.claimed.discard(intf)

    def is_kernel_driver_active(self, dev_handle: Any, intf: int) -> bool:
        self._check(dev_handle)
        return self.kernel_driver

    def detach_kernel_driver(self, dev_handle: Any, intf: int) -> None:
        self.kernel_driver = False
        self.detaches += 1

    def attach_kernel_driver(self, dev_handle: Any, intf: int) -> None:
        self.kernel_driver = True

    # --- transfers -----------------------------------------------------------------------
    def ctrl_transfer(
        self, dev_handle: Any, bmRequestType: int, bRequest: int, wValue: int, wIndex: int,
        data: Any, timeout: int,
    ) -> int:  # fmt: skip
        self._check(dev_handle)
        if bmRequestType & 0x80 and bRequest == 6 and wValue >> 8 == 3:  # GET_DESCRIPTOR string
            index = wValue & 0xFF
            text = b"\x09\x04" if index == 0 else self.strings[index].encode("utf-16-le")
            reply = bytes([2 + len(text), 3]) + text
            data[: len(reply)] = type(data)("B", reply)
            return len(reply)
        self.controls.append((bmRequestType, bRequest, wValue, wIndex))
        return 0

    def bulk_write(self, dev_handle: Any, ep: int, intf: int, data: Any, timeout: int) -> int:
        self._check(dev_handle)
        assert ep == 0x02
        self.written += bytes(data)
        return len(data)

    def bulk_read(self, dev_handle: Any, ep: int, intf: int, buff: Any, timeout: int) -> int:
        self._check(dev_handle)
        assert ep == 0x81 and len(buff) % PACKET_BYTES == 0
        if not self.script:
            raise usb.core.USBTimeoutError("Operation timed out", -7, errno.ETIMEDOUT)
        kind, payload = self.script.popleft()
        if kind == "timeout":
            raise usb.core.USBTimeoutError("Operation timed out", -7, errno.ETIMEDOUT)
        if kind == "unplug":
            self.plugged = False
            raise usb.core.USBError("No such device (it may have been disconnected)", -4,
                                    errno.ENODEV)  # fmt: skip
        # "data": as many full packets as fit, each with its status bytes; a short packet ends
        # the transfer, as on the wire.
        out = bytearray()
        while len(out) + PACKET_BYTES <= len(buff):
            piece, payload = payload[: PACKET_BYTES - 2], payload[PACKET_BYTES - 2 :]
            out += STATUS + piece
            if len(piece) < PACKET_BYTES - 2:
                break
        if payload:
            self.script.appendleft(("data", payload))
        buff[: len(out)] = type(buff)("B", out)
        return len(out)

    def replug(self) -> None:
        self.plugged = True
        self.generation += 1
        self.configuration = 0
        self.kernel_driver = True


def _decode_divisor(value: int, index: int) -> float:
    """AN232B-05's encoding: bits 0-13 the integer part, bits 14-15 of wValue and bit 0 of
    wIndex a code for the eighths (0 -> 0, 1 -> 1/2, 2 -> 1/4, 3 -> 1/8, 4 -> 3/8, 5 -> 5/8,
    6 -> 3/4, 7 -> 7/8); 0 and 1 as a whole mean 3 and 2 Mbaud."""
    if (value, index) == (0, 0):
        return 1.0
    if (value, index) == (1, 0):
        return 1.5
    code = (value >> 14) | ((index & 1) << 2)
    return (value & 0x3FFF) + (0, 4, 2, 1, 3, 5, 6, 7)[code] / 8


def test_ftdi_baud_divisors_match_the_published_table() -> None:
    # FTDI_8U232AM_48MHz_baudrate_t in Linux drivers/usb/serial/ftdi_sio.h (also AN232B-05).
    # 57600 is left out: the AM table's 0x0034 (52.0) is an AM limitation; a BM takes 1/8
    # steps and the nearest eighth, 52.125, is 0xC034 (checked by the decode below).
    table = {300: 0x2710, 600: 0x1388, 1200: 0x09C4, 2400: 0x04E2, 4800: 0x0271,
             9600: 0x4138, 19200: 0x809C, 38400: 0xC04E, 115200: 0x001A,
             230400: 0x000D, 460800: 0x4006, 921600: 0x8003}  # fmt: skip
    for baud, value in table.items():
        divisor = ftdi.bm_baud_divisor(baud)
        assert (divisor.value, divisor.index) == (value, 0), baud
    for baud in (*table, 57600, 14400, 28800, 76800, 200, 282_353, 1_000_000):
        divisor = ftdi.bm_baud_divisor(baud)
        decoded = _decode_divisor(divisor.value, divisor.index)
        assert abs(decoded - 3e6 / baud) <= 1 / 16 + 1e-9, baud  # the nearest eighth
        assert divisor.actual_baud == pytest.approx(3e6 / decoded, abs=1)
    assert ftdi.bm_baud_divisor(57600).value == 0xC034
    assert ftdi.bm_baud_divisor(3_000_000).value == 0
    assert ftdi.bm_baud_divisor(2_000_000).value == 1
    assert ftdi.bm_baud_divisor(282_353).index == 1  # 10 5/8: the code's third bit in wIndex
    assert ftdi.bm_baud_divisor(50).actual_baud == 183  # clamped to the largest divisor
    assert ftdi.data_characteristics(8, "N", 1.0) == 0x0008
    assert ftdi.data_characteristics(7, "E", 2.0) == 0x1207


def test_status_bytes_are_stripped_per_packet_not_per_read() -> None:
    transfer = STATUS + bytes(range(62)) + STATUS + b"\x01\x60tail"
    assert ftdi.strip_status(transfer, 64) == bytes(range(62)) + b"\x01\x60tail"
    assert ftdi.strip_status(STATUS, 64) == b""  # an idle packet carries no data


def _settings(**line: Any) -> UsbSettings:
    return UsbSettings(0x099E, 0x0121, "TRM001", LineSettings(**line))


def test_open_sets_the_line_and_reads_logged_bytes(gpsd_testdata: Path) -> None:
    log = (gpsd_testdata / "trimble" / "trimble-lassen_iq.log").read_bytes()
    backend = FakeFtdiBackend()
    backend.script.extend([("data", log[:1000]), ("data", b""), ("timeout", b""),
                           ("data", log[1000:])])  # fmt: skip
    source = UsbFtdiSource(_settings(baud=9600, parity="O"), backend=backend)
    with source:
        assert backend.detaches == 1 and backend.claimed == {0} and backend.configuration == 1
        requests = [(r, v, i) for _t, r, v, i in backend.controls]
        assert all(t == 0x40 for t, *_ in backend.controls)
        assert requests[0] == (ftdi.SIO_RESET, ftdi.SIO_RESET_SIO, 0)
        assert (ftdi.SIO_SET_BAUD_RATE, 0x4138, 0) in requests  # 9600
        assert (ftdi.SIO_SET_DATA, 0x0108, 0) in requests  # 8 data bits, odd parity, 1 stop
        assert (ftdi.SIO_SET_FLOW_CTRL, 0, 0) in requests
        assert (ftdi.SIO_SET_LATENCY_TIMER, 16, 0) in requests
        got = b""
        for _ in range(100):
            chunk = source.read(0.05)
            if chunk is None and not backend.script:
                break
            if chunk is not None:
                assert chunk.data  # status-only packets never make empty chunks
                got += chunk.data
        assert got == log
        source.write(b"\x10\x21\x10\x03")
        assert bytes(backend.written) == b"\x10\x21\x10\x03"
    assert backend.claimed == set() and backend.kernel_driver  # released and re-attached


def test_unplug_and_replug_rediscovers_and_resends_setup(gpsd_testdata: Path) -> None:
    log = (gpsd_testdata / "nmea" / "garmin17n.log").read_bytes()
    backend = FakeFtdiBackend()
    backend.script.extend([("data", log[:500]), ("unplug", b"")])
    states: list[bool] = []
    setup = b"$PTNLSNM,0005,01*52\r\n"
    source = open_source(
        "usb:099e:0121?serial=TRM001&baud=4800",
        setup=[setup],
        on_state=lambda active, _p: states.append(active),
        backoff=Backoff(initial_s=0.01, max_s=0.02),
        usb_backend=backend,
    )
    assert isinstance(source, ReconnectingSource)
    got = b""
    with source:
        for _ in range(20):
            chunk = source.read(0.05)
            got += chunk.data if chunk else b""
            if states[-1] is False:
                break
        assert got == log[:500] and states == [True, False]
        for _ in range(3):
            assert source.read(0.02) is None  # gone: discovery fails quietly
        backend.replug()
        backend.script.append(("data", log[500:]))
        end_s = time.monotonic() + 5.0
        while len(got) < len(log) and time.monotonic() < end_s:
            chunk = source.read(0.05)
            got += chunk.data if chunk else b""
    assert got == log
    assert states == [True, False, True, False]
    assert bytes(backend.written) == setup * 2  # the set-up went out after each open
    bauds = [v for _t, r, v, _i in backend.controls if r == ftdi.SIO_SET_BAUD_RATE]
    assert bauds == [0x0271, 0x0271]  # 4800 baud, set again after the replug
    assert backend.detaches == 2


def test_serial_number_must_match() -> None:
    backend = FakeFtdiBackend(serial_number="OTHER")
    source = UsbFtdiSource(_settings(), backend=backend)
    with pytest.raises(DeviceError, match="no such USB device"):
        source.open()


def test_cdc_acm_device_is_sent_to_the_serial_source() -> None:
    backend = FakeFtdiBackend(interface_class=0x02)
    source = UsbFtdiSource(_settings(), backend=backend)
    with pytest.raises(DeviceError, match=r"CDC-ACM.*serial:/dev/ttyACM0"):
        source.open()
