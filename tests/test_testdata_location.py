"""Where the tests find their data: one folder holding gpsd/ and real/ (README, Tests)."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import REPO_ROOT, TESTDATA_ENV, testdata, testdata_root


def test_the_default_is_shared_testdata_beside_the_checkout(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv(TESTDATA_ENV, raising=False)
    assert testdata_root() == REPO_ROOT.parent / "shared" / "testdata"


def test_the_variable_names_the_folder_of_both_gpsd_and_real(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    for name in ("gpsd", "real"):
        (tmp_path / name).mkdir()
    monkeypatch.setenv(TESTDATA_ENV, str(tmp_path))
    assert testdata("gpsd") == tmp_path / "gpsd"
    assert testdata("real") == tmp_path / "real"


def test_every_test_reads_its_data_through_the_helper() -> None:
    """No test builds a path to the shared data itself (conftest.testdata is the one way)."""
    offenders = [
        path.name
        for path in sorted(Path(__file__).parent.glob("*.py"))
        if path.name not in {"conftest.py", Path(__file__).name}
        and any(s in path.read_text() for s in ('"shared"', "../shared", TESTDATA_ENV))
    ]
    assert offenders == []
