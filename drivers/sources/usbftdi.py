"""A receiver behind an FTDI USB-serial chip, driven from user space with pyusb (``usb:``).

For Trimble's 099e:0121 cable (an FT232BM with Trimble's vendor id, which the kernel's
ftdi_sio does not bind) and any FTDI-based adapter that should not go through a tty. On open
it finds the device by vendor:product[:serial], detaches a kernel driver, sets the
configuration, claims the interface, finds the bulk IN/OUT endpoints, and sets the line
(reset, baud divisor, data bits/parity/stop bits, no flow control, DTR/RTS high, latency
timer, purge). Reads ask for a multiple of wMaxPacketSize and strip the two FTDI status
bytes from every packet.

A read timeout (``USBTimeoutError``) is idle; a vanished device (``USBError`` with errno
ENODEV, libusb -4) raises :class:`DeviceLostError`, and the reconnecting wrapper rediscovers
it by vendor:product:serial. A device that presents CDC-ACM (interface class 0x02/0x0A) is
a tty (``/dev/ttyACMn``): this source refuses it and says to use ``serial:``.
"""

from __future__ import annotations

import errno
import logging
import threading
import time
from typing import Any

import usb.core
import usb.util

from markovgps.core.errors import DeviceError, DeviceLostError

from . import ftdi
from .base import ByteSource, Chunk
from .uri import LineSettings, UsbSettings

log = logging.getLogger(__name__)

FTDI_VENDOR_ID = 0x0403
KNOWN_FTDI_DEVICES = frozenset({(0x099E, 0x0121)})  # Trimble "USB <-> Serial Cable"
CDC_CLASSES = (0x02, 0x0A)
VENDOR_CLASS = 0xFF
LIBUSB_ERROR_NO_DEVICE = -4
CONTROL_TIMEOUT_MS = 1000
WRITE_TIMEOUT_MS = 2000
READ_PACKETS = 8  # packets asked for per bulk read


def _is_gone(err: usb.core.USBError) -> bool:
    return bool(err.errno == errno.ENODEV or err.backend_error_code == LIBUSB_ERROR_NO_DEVICE)


class UsbFtdiSource(ByteSource):
    """Raw bytes from an FTDI chip over pyusb; ``backend`` is for tests (a pyusb backend)."""

    def __init__(self, settings: UsbSettings, backend: Any = None, name: str | None = None):
        self._settings = settings
        self._backend = backend
        ids = f"{settings.vendor_id:04x}:{settings.product_id:04x}"
        self._name = name or f"usb:{ids}" + (
            f":{settings.serial_number}" if settings.serial_number else ""
        )
        self._dev: Any = None
        self._ep_in: Any = None
        self._ep_out: Any = None
        self._packet_bytes = 64
        self._detached = False
        self._lock = threading.Lock()

    @property
    def path(self) -> str:
        return self._name

    @property
    def serial_line(self) -> LineSettings:
        return self._settings.line

    def open(self) -> None:
        dev = self._find()
        try:
            self._claim(dev)
            self._set_line(dev)
        except usb.core.USBError as err:
            self._release(dev)
            if _is_gone(err):
                raise DeviceLostError(f"{self._name}: vanished while opening: {err}") from err
            raise DeviceLostError(f"{self._name}: cannot set up: {err}") from err
        except DeviceError:
            self._release(dev)
            raise
        with self._lock:
            self._dev = dev
        log.info("opened %s (%d-byte packets)", self._name, self._packet_bytes)

    def _find(self) -> Any:
        s = self._settings
        try:
            found = list(
                usb.core.find(
                    find_all=True,
                    idVendor=s.vendor_id,
                    idProduct=s.product_id,
                    backend=self._backend,
                )
            )
        except usb.core.NoBackendError as err:
            raise DeviceError(f"{self._name}: no libusb backend available: {err}") from err
        for dev in found:
            if s.serial_number is None:
                return dev
            try:
                serial_number = dev.serial_number
            except (usb.core.USBError, ValueError) as err:
                log.debug("%s: cannot read a serial number: %s", self._name, err)
                continue
            if serial_number == s.serial_number:
                return dev
        raise DeviceLostError(f"{self._name}: no such USB device plugged in")

    def _claim(self, dev: Any) -> None:
        s = self._settings
        try:
            cfg = dev.get_active_configuration()
        except usb.core.USBError:
            dev.set_configuration()
            cfg = dev.get_active_configuration()
        classes = {intf.bInterfaceClass for intf in cfg}
        if classes & set(CDC_CLASSES):
            raise DeviceError(
                f"{self._name} is a CDC-ACM device: the kernel's cdc_acm driver makes it a tty; "
                "use serial:/dev/ttyACM0 (or its /dev/serial/by-id/ path) instead of usb:"
            )
        intf = usb.util.find_descriptor(cfg, bInterfaceNumber=s.interface)
        if intf is None:
            raise DeviceError(f"{self._name}: no interface {s.interface}")
        is_ftdi = dev.idVendor == FTDI_VENDOR_ID or (dev.idVendor, dev.idProduct) in (
            KNOWN_FTDI_DEVICES
        )
        if intf.bInterfaceClass != VENDOR_CLASS or not is_ftdi:
            raise DeviceError(
                f"{self._name}: interface class 0x{intf.bInterfaceClass:02x} of "
                f"{dev.idVendor:04x}:{dev.idProduct:04x} is not an FTDI vendor interface; "
                "only FTDI chips are supported over usb:"
            )
        if dev.is_kernel_driver_active(s.interface):
            dev.detach_kernel_driver(s.interface)
            self._detached = True
        usb.util.claim_interface(dev, intf)

        def bulk(direction: int) -> Any:
            return usb.util.find_descriptor(
                intf,
                custom_match=lambda e: (
                    usb.util.endpoint_direction(e.bEndpointAddress) == direction
                    and usb.util.endpoint_type(e.bmAttributes) == usb.util.ENDPOINT_TYPE_BULK
                ),
            )

        self._ep_in = bulk(usb.util.ENDPOINT_IN)
        self._ep_out = bulk(usb.util.ENDPOINT_OUT)
        if self._ep_in is None:
            raise DeviceError(f"{self._name}: interface {s.interface} has no bulk IN endpoint")
        self._packet_bytes = int(self._ep_in.wMaxPacketSize)
        if self._packet_bytes <= ftdi.STATUS_BYTES:
            raise DeviceError(f"{self._name}: bulk IN packet size {self._packet_bytes}")

    def _set_line(self, dev: Any) -> None:
        line = self._settings.line
        port = 0  # wIndex port for single-interface chips (FT232BM/R), as ftdi_sio uses
        divisor = ftdi.bm_baud_divisor(line.baud)
        if abs(divisor.actual_baud - line.baud) > line.baud * 0.03:
            raise DeviceError(f"{self._name}: {line.baud} baud is not reachable (FT232BM)")

        def control(request: int, value: int, index: int = port) -> None:
            dev.ctrl_transfer(ftdi.REQUEST_OUT, request, value, index, None, CONTROL_TIMEOUT_MS)

        control(ftdi.SIO_RESET, ftdi.SIO_RESET_SIO)
        control(ftdi.SIO_SET_BAUD_RATE, divisor.value, divisor.index | port)
        control(
            ftdi.SIO_SET_DATA,
            ftdi.data_characteristics(line.bytesize, line.parity, line.stopbits),
        )
        control(ftdi.SIO_SET_FLOW_CTRL, 0, ftdi.FLOW_NONE | port)
        control(ftdi.SIO_SET_MODEM_CTRL, ftdi.MODEM_DTR_RTS_HIGH)
        control(ftdi.SIO_SET_LATENCY_TIMER, self._settings.latency_ms)
        control(ftdi.SIO_RESET, ftdi.SIO_RESET_PURGE_RX)
        control(ftdi.SIO_RESET, ftdi.SIO_RESET_PURGE_TX)

    def _release(self, dev: Any) -> None:
        """Release the interface, give it back to the kernel driver, free the handle."""
        try:
            usb.util.release_interface(dev, self._settings.interface)
            if self._detached:
                dev.attach_kernel_driver(self._settings.interface)
        except usb.core.USBError as err:  # the device may be gone already
            log.debug("%s: release: %s", self._name, err)
        self._detached = False
        usb.util.dispose_resources(dev)

    def close(self) -> None:
        with self._lock:
            dev, self._dev = self._dev, None
        if dev is not None:
            self._release(dev)

    def read(self, timeout_s: float) -> Chunk | None:
        ep = self._ep_in
        if self._dev is None or ep is None:
            raise DeviceLostError(f"{self._name}: not open")
        deadline_s = time.monotonic() + timeout_s
        while True:
            remaining_ms = max(1, round((deadline_s - time.monotonic()) * 1000))
            try:
                transfer = ep.read(self._packet_bytes * READ_PACKETS, timeout=remaining_ms)
            except usb.core.USBTimeoutError:
                return None
            except usb.core.USBError as err:
                raise DeviceLostError(f"{self._name}: read failed: {err}") from err
            data = ftdi.strip_status(bytes(transfer), self._packet_bytes)
            if data:
                return Chunk(data, time.time())
            # FTDI chips send status-only packets every latency period: not data.
            if time.monotonic() >= deadline_s:
                return None

    def write(self, data: bytes) -> None:
        with self._lock:
            if self._dev is None or self._ep_out is None:
                raise DeviceLostError(f"{self._name}: not open (or no bulk OUT endpoint)")
            try:
                self._ep_out.write(data, timeout=WRITE_TIMEOUT_MS)
            except usb.core.USBError as err:
                raise DeviceLostError(f"{self._name}: write failed: {err}") from err
