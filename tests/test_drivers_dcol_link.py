"""DCOL commands (bytes from the receiverhelp packet tables) and the handshake policy."""

from __future__ import annotations

from markovgps.drivers.dcol_link import (
    ACK,
    ENQ,
    NAK,
    CommandStep,
    DcolHandshake,
    LinkState,
    StepResult,
    default_steps,
    getopt,
    getraw,
    getserial,
    getstat1,
    getsvdata,
    gettime,
)


def test_command_bytes() -> None:
    # STX status type length data checksum ETX; checksum = status+type+length+data mod 256.
    assert getserial().hex() == "020006000603"
    assert getstat1().hex() == "020008000803"
    assert gettime().hex() == "020014001403"
    assert getopt().hex() == "02004a004a03"
    assert getraw(0).hex() == "020056030001005a03"  # measurements, concise
    assert getraw(0, concise=False, enhanced=True).hex() == "020056030002005b03"
    assert getraw(1, concise=True, enhanced=True).hex() == "020056030100005a03"  # flags cleared
    assert getsvdata(1, 17).hex() == "020054030111006903"  # 0x54+3+1+0x11 = 0x69
    assert getsvdata(3).hex() == "020054030300005a03"


def _steps() -> list[CommandStep]:
    return [
        CommandStep("serial", getserial(), 0x07),
        CommandStep("raw", getraw(0), 0x57),
        CommandStep("ack-only", b"\x02\x00\x4f\x00\x4f\x03", None),
    ]


def test_handshake_happy_path() -> None:
    hs = DcolHandshake(_steps(), timeout_s=1.0, retries=1)
    assert hs.start(0.0) == bytes((ENQ,))
    assert hs.state is LinkState.PROBING
    assert hs.on_bytes(b"\x00\x06", 0.1) == getserial()
    assert hs.on_packet(0x55, 0.2) == b""  # not the reply we wait for
    assert hs.on_packet(0x07, 0.3) == getraw(0)
    assert hs.on_packet(0x57, 0.4) == b"\x02\x00\x4f\x00\x4f\x03"
    assert hs.on_ack(0.5) == b""
    assert hs.state is LinkState.READY and hs.deadline_s is None
    assert [r.outcome for r in hs.results] == ["ok", "ok", "ok"]


def test_nak_marks_option_missing_and_moves_on() -> None:
    hs = DcolHandshake(_steps())
    hs.start(0.0)
    hs.on_ack(0.0)
    hs.on_packet(0x07, 0.1)
    assert hs.on_bytes(bytes((NAK,)), 0.2) == b"\x02\x00\x4f\x00\x4f\x03"
    assert hs.missing == ["raw"]


def test_timeouts_retry_then_give_up() -> None:
    hs = DcolHandshake(_steps(), timeout_s=1.0, retries=2)
    hs.start(0.0)
    assert hs.poll(0.5) == b""
    assert hs.poll(1.0) == bytes((ENQ,))
    assert hs.poll(2.0) == bytes((ENQ,))
    assert hs.poll(3.0) == b"" and hs.state is LinkState.NO_LINK
    assert hs.on_ack(3.5) == b""  # too late: restart explicitly
    assert hs.start(4.0) == bytes((ENQ,)) and hs.on_ack(4.1) == getserial()
    assert hs.poll(5.1) == getserial() and hs.poll(6.1) == getserial()
    assert hs.poll(7.1) == getraw(0)  # serial never answered
    assert hs.results == [StepResult("serial", "timeout")]


def test_ack_for_an_ack_step_only() -> None:
    hs = DcolHandshake([CommandStep("idle", b"\x02\x00\x4f\x00\x4f\x03", None)])
    hs.start(0.0)
    hs.on_ack(0.0)
    assert hs.on_packet(0x4F, 0.1) == b""  # a packet does not answer an ACK step
    hs.on_ack(0.2)
    assert hs.state is LinkState.READY


def test_default_steps_are_well_formed_packets() -> None:
    for step in default_steps():
        p = step.packet
        assert p[0] == 2 and p[-1] == 3 and p[3] == len(p) - 6
        assert sum(p[1:-2]) & 0xFF == p[-2]
    assert ACK == 6
