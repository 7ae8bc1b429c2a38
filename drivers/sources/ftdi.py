"""FTDI USB-serial chips in vendor mode: control requests, baud divisor, status bytes.

Trimble's 099e:0121 "USB <-> Serial Cable" is an FT232BM-class FTDI chip (bcdDevice 4.00)
with Trimble's vendor id, which Linux's ftdi_sio does not bind by default. Driving it from
pyusb needs the FTDI vendor requests below, and every bulk IN packet starts with two
modem-status bytes that are not data.

Sources (read, not copied): request numbers and argument layouts as in pyftdi
(eblot/pyftdi ``pyftdi/ftdi.py``: SIO_REQ_*, FRAC_DIV_CODE); the divisor encoding follows
libftdi's ``ftdi_to_clkbits`` for BM-class chips (3 MHz reference = 48 MHz / 16, three
fractional bits in eighths, the fraction sent as a code {0, 3, 2, 4, 1, 5, 6, 7} in bits
14-15 of wValue and bit 0 of wIndex), which matches FTDI application note AN232B-05
("Configuring FT232R, FT2232 and FT232B Baud Rates"), e.g. 9600 baud -> 0x4138.
"""

from __future__ import annotations

from dataclasses import dataclass

REQUEST_OUT = 0x40  # vendor request, host to device, recipient device

SIO_RESET = 0x00
SIO_SET_MODEM_CTRL = 0x01
SIO_SET_FLOW_CTRL = 0x02
SIO_SET_BAUD_RATE = 0x03
SIO_SET_DATA = 0x04
SIO_SET_LATENCY_TIMER = 0x09

SIO_RESET_SIO = 0
SIO_RESET_PURGE_RX = 1
SIO_RESET_PURGE_TX = 2

FLOW_NONE = 0x0000
FLOW_RTS_CTS = 0x0100  # in the high byte of wIndex
MODEM_DTR_RTS_HIGH = 0x0303  # mask bits (high byte) and values (low byte) for DTR and RTS

PARITY_CODES = {"N": 0, "O": 1, "E": 2, "M": 3, "S": 4}
STOPBIT_CODES = {1.0: 0, 1.5: 1, 2.0: 2}

STATUS_BYTES = 2  # modem + line status at the start of every IN packet
BM_REFERENCE_HZ = 48_000_000 // 16
_FRACTION_CODES = (0, 3, 2, 4, 1, 5, 6, 7)  # eighths -> the chip's 3-bit code
_MAX_DIVISOR_EIGHTHS = 0x1FFFF


@dataclass(frozen=True, slots=True)
class BaudDivisor:
    """The SIO_SET_BAUD_RATE arguments for a requested rate, and the rate actually set."""

    value: int  # wValue
    index: int  # wIndex (bit 0: high bit of the fraction code); OR the port in for multi-port
    actual_baud: int


def bm_baud_divisor(baud: int) -> BaudDivisor:
    """The FT232BM divisor for ``baud`` (bits/s), rounded to the nearest eighth."""
    if baud <= 0:
        raise ValueError(f"baud must be positive, not {baud}")
    if baud >= BM_REFERENCE_HZ:
        return BaudDivisor(0, 0, BM_REFERENCE_HZ)  # divisor code 0 means 3 Mbaud
    if baud >= BM_REFERENCE_HZ * 2 // 3:
        return BaudDivisor(1, 0, BM_REFERENCE_HZ * 2 // 3)  # code 1 means 2 Mbaud
    sixteenths = BM_REFERENCE_HZ * 16 // baud
    eighths = min(_MAX_DIVISOR_EIGHTHS, (sixteenths + 1) // 2)
    encoded = (eighths >> 3) | (_FRACTION_CODES[eighths & 7] << 14)
    actual = (BM_REFERENCE_HZ * 16 // eighths + 1) // 2
    return BaudDivisor(encoded & 0xFFFF, encoded >> 16, actual)


def data_characteristics(bytesize: int, parity: str, stopbits: float) -> int:
    """The SIO_SET_DATA wValue: bits 0-7 data bits, 8-10 parity, 11-13 stop bits."""
    return bytesize | (PARITY_CODES[parity] << 8) | (STOPBIT_CODES[stopbits] << 11)


def strip_status(transfer: bytes, packet_bytes: int) -> bytes:
    """The data of a bulk IN transfer: drop the two status bytes of each packet in it."""
    if packet_bytes <= STATUS_BYTES:
        raise ValueError(f"packet size {packet_bytes} leaves no room for data")
    return b"".join(
        transfer[start + STATUS_BYTES : start + packet_bytes]
        for start in range(0, len(transfer), packet_bytes)
    )
