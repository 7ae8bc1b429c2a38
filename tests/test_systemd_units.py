"""The systemd units and the udev rules in systemd/.

``systemd-analyze verify`` insists that ExecStart= names an existing executable; the units name
/usr/local/bin/markovgpsd (pip's console script), which is not installed on a build machine,
so the tests check temporary copies whose ExecStart points at ``true``.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from conftest import REPO_ROOT, require_program

from markovgps.daemon.service.server import NMEA_FD_NAME

UNITS = REPO_ROOT / "systemd"
SERVICES = ("markovgps.service", "markovgps@.service")
SOCKETS = ("markovgps.socket", "markovgps-nmea.socket")
MAX_EXPOSURE = 2.5


@pytest.fixture
def unit_copies(tmp_path: Path) -> Path:
    true = require_program("true")
    for name in (*SERVICES, *SOCKETS):
        text = (UNITS / name).read_text()
        assert "ExecStart=/usr/local/bin/markovgpsd " in text or name.endswith(".socket")
        (tmp_path / name).write_text(text.replace("/usr/local/bin/markovgpsd", true))
    return tmp_path


def test_exec_start_is_the_packaged_console_script() -> None:
    scripts = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert "markovgpsd" in scripts


def test_units_verify_clean(unit_copies: Path) -> None:
    analyze = require_program("systemd-analyze")
    names = [str(unit_copies / n) for n in (*SERVICES, *SOCKETS)]
    result = subprocess.run([analyze, "verify", *names], capture_output=True, text=True,
                            timeout=60, check=False, cwd=unit_copies)  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert result.stderr.strip() == "" and result.stdout.strip() == ""


@pytest.mark.parametrize("name", SERVICES)
def test_security_exposure_is_low(unit_copies: Path, name: str) -> None:
    analyze = require_program("systemd-analyze")
    result = subprocess.run([analyze, "security", "--offline=true", str(unit_copies / name)],
                            capture_output=True, text=True, timeout=60, check=False)  # fmt: skip
    match = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", result.stdout)
    assert match, result.stdout + result.stderr
    assert float(match.group(1)) <= MAX_EXPOSURE, result.stdout


def test_service_settings_the_daemon_relies_on() -> None:
    text = (UNITS / "markovgps.service").read_text()
    for setting in ("Type=notify", "RestartPreventExitStatus=78", "WatchdogSec=",
                    "DynamicUser=yes", "DevicePolicy=closed", "DeviceAllow=char-ttyUSB rw",
                    "DeviceAllow=char-ttyACM rw", "DeviceAllow=char-usb_device rw",
                    "SupplementaryGroups=dialout plugdev",
                    "Requires=markovgps.socket"):  # fmt: skip
        assert setting in text, setting
    socket_unit = (UNITS / "markovgps.socket").read_text()
    assert "ListenStream=127.0.0.1:2948" in socket_unit
    assert "ListenStream=/run/markovgps/markovgps.sock" in socket_unit
    assert "FileDescriptorName=gpsd-json" in socket_unit
    # the name GpsdServer.start_listeners looks for
    assert f"FileDescriptorName={NMEA_FD_NAME}" in (UNITS / "markovgps-nmea.socket").read_text()
    template = (UNITS / "markovgps@.service").read_text()
    assert "--config /etc/markovgps/%i.toml" in template


# -- udev --------------------------------------------------------------------------------------

_RULE_ITEM = re.compile(
    r'\s*(?P<key>[A-Z_]+)(?:\{(?P<attr>[^}]+)\})?\s*(?P<op>==|!=|\+=|-=|:=|=)\s*"(?P<value>[^"]*)"\s*'
)


def _rules() -> list[list[tuple[str, str | None, str, str]]]:
    rules = []
    for line in (UNITS / "99-markovgps.rules").read_text().splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        items = []
        for piece in line.split('",'):
            part = piece if piece.endswith('"') else piece + '"'
            match = _RULE_ITEM.fullmatch(part)
            assert match, f"not udev syntax: {part!r} in {line!r}"
            items.append((match["key"], match["attr"], match["op"], match["value"]))
        rules.append(items)
    return rules


def test_udev_rules_parse_and_cover_the_receivers() -> None:
    rules = _rules()
    matched = [{k + (a or ""): v for k, a, _, v in r} for r in rules]
    ids = {(m.get("ATTRSidVendor"), m.get("ATTRSidProduct")) for m in matched}
    for vendor_product in [("099e", None), ("0403", "6001"), ("0403", "6015"),
                           ("067b", "2303"), ("10c4", "ea60"), ("1a86", "7523")]:  # fmt: skip
        assert vendor_product in ids
    assert any(("ATTRS", "idVendor", "==", "1546") in r for r in rules)
    new_id = [r for r in rules if any("new_id" in v for *_, v in r)]
    assert new_id and ("ATTR", "idProduct", "==", "0121") in new_id[0]
    assert "echo 099e 0121 > /sys/bus/usb-serial/drivers/ftdi_sio/new_id" in str(new_id[0])
    tagged = [r for r in rules if ("TAG", None, "+=", "systemd") in r]
    assert any(("SYMLINK", None, "+=", "gps-markovgps") in r for r in tagged)
    labels = {v for r in rules for k, _, _, v in r if k == "LABEL"}
    gotos = {v for r in rules for k, _, _, v in r if k == "GOTO"}
    assert gotos <= labels


def test_udev_rules_sort_before_systemds_own() -> None:
    # TAG+="systemd" must be set before 99-systemd.rules turns tags into device units.
    assert sorted(["99-markovgps.rules", "99-systemd.rules"])[0] == "99-markovgps.rules"


# -- MemoryDenyWriteExecute ----------------------------------------------------------------------

_MDWE_PROBE = """
import ctypes, sys
libc = ctypes.CDLL(None, use_errno=True)
PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN = 65, 1
if libc.prctl(PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN, 0, 0, 0) != 0:
    print("unsupported"); sys.exit(0)
import mmap
try:
    mmap.mmap(-1, 4096, prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC)
    print("not enforced"); sys.exit(0)
except OSError:
    pass
import numpy, numpy.linalg
numpy.linalg.cholesky(numpy.eye(12) * 2.0)
import markovgps.daemon.service.server, markovgps.daemon.service.gpsd_json
import markovgps.core.confidence
markovgps.core.confidence.sphere_radius_m([1.0, 2.0, 3.0])
import usb.core, usb.backend.libusb1
usb.backend.libusb1.get_backend()
callback = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_int)(lambda x: x + 1)
assert callback(1) == 2
print("ok")
"""


def test_memory_deny_write_execute_is_tolerated() -> None:
    # The kernel's PR_SET_MDWE refuses the same mappings as MemoryDenyWriteExecute=yes.
    result = subprocess.run([sys.executable, "-c", _MDWE_PROBE], capture_output=True,
                            text=True, timeout=60, check=False)  # fmt: skip
    if result.stdout.strip() in ("unsupported", "not enforced"):
        pytest.skip(f"kernel without PR_SET_MDWE: {result.stdout.strip()}")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"


_PROC_SUBSET_PROBE = (
    "mount -t proc -o subset=pid,hidepid=invisible proc /proc || exit 77; "
    "test ! -e /proc/cpuinfo || exit 78; "
    '"$0" -c "import numpy, numpy.linalg, markovgps.daemon.service.server, usb.backend.libusb1; '
    "numpy.linalg.inv(numpy.eye(50)); usb.backend.libusb1.get_backend(); print('ok')\""
)


def test_proc_subset_pid_is_tolerated() -> None:
    # ProcSubset=pid and ProtectProc=invisible give the service a /proc without /proc/cpuinfo
    # and friends; mount such a /proc in private namespaces (needs root) and import the stack.
    unshare = require_program("unshare")
    result = subprocess.run([unshare, "-m", "-p", "-f", "sh", "-c", _PROC_SUBSET_PROBE,
                             sys.executable], capture_output=True, text=True, timeout=60,
                            check=False)  # fmt: skip
    if result.returncode in (1, 77) and result.stdout.strip() != "ok":
        pytest.skip(f"cannot mount a private /proc here: {result.stderr.strip()[:200]}")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"
