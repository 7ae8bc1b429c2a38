"""Our RT17 single-point fixes against RTKLIB's ``rnx2rtkp -p 0``, at issue 10's targets.

``bench/spp_vs_rtklib.py`` does the comparison (convbin to RINEX, rnx2rtkp with GPS only,
15-degree mask, broadcast ionosphere, Saastamoinen; epochs matched in UTC); this test runs it
on one file, ``rt17ce_20140706`` (L1 Doppler; two epochs fail the residual test and are
solved only by our RAIM exclusion), with the file's ephemerides loaded first as rnx2rtkp
has them. Targets: median 3-D difference <= 0.3 m, 95th percentile <= 1 m, the same epochs
solved within 2 %, the static antenna's Doppler speed RMS <= 0.1 m/s.
"""

from __future__ import annotations

import importlib.util
import sys
import tempfile
from pathlib import Path
from types import ModuleType

from conftest import REPO_ROOT, require_program
from rt17_data import rt17_file

from markovgps.core.gnss.spp import SppOptions


def _bench() -> ModuleType:
    path = REPO_ROOT / "bench" / "spp_vs_rtklib.py"
    spec = importlib.util.spec_from_file_location("spp_vs_rtklib", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_rt17_fixes_match_rnx2rtkp_within_the_targets() -> None:
    require_program("convbin")
    require_program("rnx2rtkp")
    bench = _bench()
    rt17 = rt17_file("rt17ce_20140706.rt17")
    with tempfile.TemporaryDirectory(prefix="spp-test-") as tmp:
        rtk = bench.run_rtklib(rt17, "2014/07/06", Path(tmp))
    ours = bench.run_ours(rt17, ephemerides_first=True)
    assert len(rtk.solutions) > 100
    assert abs(len(ours.fixes) - len(rtk.solutions)) <= 0.02 * len(rtk.solutions)
    cmp = bench.compare(ours, rtk)
    assert cmp.matched >= 0.98 * len(rtk.solutions)
    assert cmp.median_m <= 0.3
    assert cmp.p95_m <= 1.0
    rms = bench.speed_rms_mps(ours)
    assert rms is not None and rms <= 0.1


def test_iono_free_option_matches_rnx2rtkp_dual_frequency() -> None:
    """C1/P2 ionosphere-free against rnx2rtkp's ``dual-freq`` on ``rt17e`` (C1C and C2W).
    RINEX prints ranges to 1 mm (sigma 0.29 mm); the combination multiplies that by
    sqrt(2.546^2 + 1.546^2) = 3.0 and the geometry by a PDOP of 2-10: centimetres at most."""
    require_program("convbin")
    require_program("rnx2rtkp")
    bench = _bench()
    rt17 = rt17_file("rt17e_20140706.rt17")
    with tempfile.TemporaryDirectory(prefix="spp-test-") as tmp:
        rtk = bench.run_rtklib(
            rt17, "2014/07/06", Path(tmp), options=bench.RTKLIB_IONO_FREE_OPTIONS
        )
    ours = bench.run_ours(rt17, ephemerides_first=True, options=SppOptions(ionosphere_free=True))
    assert abs(len(ours.fixes) - len(rtk.solutions)) <= 0.02 * len(rtk.solutions)
    cmp = bench.compare(ours, rtk)
    assert cmp.matched >= 0.98 * len(rtk.solutions)
    assert cmp.median_m <= 0.03
    assert cmp.p95_m <= 0.1
