"""markovgps evaluate: the command on real recordings and on the simulator."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from markovgps.core.evaluation import score
from markovgps.daemon.commands.cli import main
from markovgps.daemon.commands.evaluate.session import evaluate_session
from markovgps.daemon.config import load_daemon_config

NAGOYA = "nagoya-urban-drive"


def test_nagoya_raw_scores_equal_a_direct_computation(real_testdata: Path) -> None:
    """The raw series' scores are the receiver's .pos against the Applanix .pos, computed
    here directly from the two files' epochs matched by time."""
    import numpy as np

    from markovgps.core.evaluation import enu_series
    from markovgps.core.frames import LocalFrame
    from markovgps.daemon.tracking.truth import decode_session_file, epoch_positions

    rover, ref = (
        real_testdata / NAGOYA / "rover_1Hz_spp.pos",
        real_testdata / NAGOYA / "reference_1Hz.pos",
    )
    result = evaluate_session(str(rover), str(ref), load_daemon_config(None))
    raw = result.evaluation.scores["raw"]
    t_rov, p_rov = epoch_positions(decode_session_file(rover)[0])
    t_ref, p_ref = epoch_positions(decode_session_file(ref)[0])
    index = {t: k for k, t in enumerate(t_ref)}
    k = [index[t] for t in t_rov]
    frame = LocalFrame(*p_ref[k[0]])
    direct = score(t_rov, enu_series(frame, *p_ref[k].T), enu_series(frame, *p_rov.T))
    assert raw.matched == direct.matched == 550 and raw.unmatched == 0
    assert raw.rms_enu_m == pytest.approx(direct.rms_enu_m, rel=1e-9)
    assert raw.h_worst_m == pytest.approx(direct.h_worst_m, rel=1e-9)
    assert raw.rms_h_m == pytest.approx(14.33, abs=0.01)  # issue 9's figure: 14.3 m
    assert set(result.evaluation.scores) == {"raw", "filtered", "smoothed", "baseline"}
    assert np.isfinite(result.evaluation.scores["filtered"].nees_enu or [math.nan]).all()


def test_cli_json_window_and_plots(
    real_testdata: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    rover = real_testdata / NAGOYA / "rover_1Hz_spp.pos"
    ref = real_testdata / NAGOYA / "reference_1Hz.pos"
    status = main(
        [
            "evaluate", str(rover), "--truth", str(ref), "--json",
            "--start", "06:10", "--end", "06:15", "--plots", str(tmp_path / "plots"),
        ]
    )  # fmt: skip
    assert status == 0
    obj = json.loads(capsys.readouterr().out)
    raw = obj["scores"]["raw"]
    # 06:10-06:15 UTC: the rover's epochs in that window (UTC = GPST - 18 s)
    lines = [ln for ln in rover.read_text().splitlines() if ln[:4] == "2023"]
    in_window = [ln for ln in lines if "06:10:18" <= ln[11:19] < "06:15:18"]
    assert raw["matched"] == len(in_window)
    assert obj["window"] == "[06:10, 06:15)"
    assert set(obj["never_worse_than_raw"]) == {"filtered", "smoothed"}
    names = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert names == [
        "error_east.png",
        "error_north.png",
        "error_up.png",
        "horizontal_error.png",
        "track.png",
    ]


def test_simulator_needs_no_truth_file(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "sim:?motion=walk&seed=2", "--max-epochs", "300"]) == 0
    out = capsys.readouterr().out
    assert "truth: the simulator's truth" in out and "matched: 300" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["no-such-file.pos", "--truth", "mean"], "no such file"),
        (["sim:?motion=walk", "--truth", "mean"], "never ends"),
    ],
)
def test_user_errors_are_messages(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["evaluate", *args]) == 2
    assert message in capsys.readouterr().err


def test_bad_truth_is_a_message(real_testdata: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rover = real_testdata / NAGOYA / "rover_1Hz_spp.pos"
    assert main(["evaluate", str(rover), "--truth", "fix:1,2"]) == 2
    assert "three numbers" in capsys.readouterr().err
