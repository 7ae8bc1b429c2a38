"""The saved filter state on disk: read without blocking, checked in full before use.

The state file (written by the daemon, see :mod:`markovgps.daemon.service.service`) is
JSON: ``version``, ``design`` (the model it belongs to), ``time_s`` (the receiver time of
the estimate, s), ``reference`` ([lat_deg, lon_deg, alt_m] of the local frame), ``x`` (the
state mean, n values), ``P`` (its covariance, n x n) and ``adaptive`` (the self-calibration
state or null).

:func:`read_state_file` opens only a regular file, without blocking (``O_NONBLOCK``, then
``fstat``: a FIFO or a device at the path is refused, not waited on) and at most
:data:`MAX_STATE_BYTES`. :func:`check_state` returns a :class:`SavedState` or the reason the
state cannot be used: every value finite, the shapes right, the covariance symmetric and
positive definite (no eigenvalue below -1e-9 of the largest variance, which is rounding), the
reference a point on the Earth.
"""

from __future__ import annotations

import json
import math
import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: A state file larger than this is not read (a 12-state state with self-calibration is
#: well under 100 KiB).
MAX_STATE_BYTES = 4 * 1024 * 1024
#: Relative asymmetry of the covariance allowed: what a float64 round trip leaves.
_SYMMETRY_RTOL = 1e-9
#: An eigenvalue of P below -this x its largest variance is not rounding: P is not definite.
_DEFINITE_RTOL = 1e-9

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True, eq=False)
class SavedState:
    """A checked state: ``mean`` (n,), ``covariance`` (n, n), symmetric positive definite."""

    time_s: float
    reference: tuple[float, float, float]  # lat_deg, lon_deg, alt_m
    mean: FloatArray
    covariance: FloatArray
    adaptive: dict[str, Any] | None


def read_state_file(path: Path) -> object:
    """The parsed JSON of ``path`` (any JSON value: :func:`check_state` judges it). Raises
    FileNotFoundError when there is no file, ValueError with the reason when it is not a
    regular file, too large, unreadable or not JSON."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise ValueError(exc.strerror or str(exc)) from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ValueError(f"not a regular file ({_kind(info.st_mode)})")
        if info.st_size > MAX_STATE_BYTES:
            raise ValueError(f"{info.st_size} bytes, more than {MAX_STATE_BYTES}")
        data = os.read(fd, MAX_STATE_BYTES + 1)
    except OSError as exc:
        raise ValueError(exc.strerror or str(exc)) from None
    finally:
        os.close(fd)
    try:
        return json.loads(data)
    except RecursionError:
        raise ValueError("JSON nested too deeply") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"not JSON: {exc}") from None


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a file"


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _finite_vector(value: object, n: int, name: str) -> FloatArray | str:
    if not isinstance(value, list) or len(value) != n:
        return f"{name} is not a list of {n} numbers"
    if not all(_is_number(v) for v in value):
        return f"{name} holds a value that is not a number"
    array = np.array(value, dtype=np.float64)
    if not np.all(np.isfinite(array)):
        return f"{name} holds a value that is not finite"
    return array


def check_state(state: object, *, version: int, design: str, n_states: int) -> SavedState | str:
    """``state`` (parsed JSON) as a :class:`SavedState`, or the reason it cannot be used."""
    if not isinstance(state, dict):
        return f"not a JSON object (found {type(state).__name__})"
    if state.get("version") != version:
        return f"version {state.get('version')!r}, expected {version}"
    if state.get("design") != design:
        return "saved for another model (the configuration changed)"
    time_s = state.get("time_s")
    if not _is_number(time_s) or not math.isfinite(float(time_s)):  # type: ignore[arg-type]
        return "time_s is not a finite number"
    ref = _finite_vector(state.get("reference"), 3, "reference")
    if isinstance(ref, str):
        return ref
    if not (-90.0 <= ref[0] <= 90.0 and -180.0 <= ref[1] <= 180.0 and abs(ref[2]) < 1e6):
        return "reference is not a point on the Earth (lat_deg, lon_deg, alt_m)"
    mean = _finite_vector(state.get("x"), n_states, "x")
    if isinstance(mean, str):
        return mean
    rows = state.get("P")
    if not isinstance(rows, list) or len(rows) != n_states:
        return f"P is not {n_states} x {n_states}"
    checked = [_finite_vector(row, n_states, "P") for row in rows]
    bad = next((c for c in checked if isinstance(c, str)), None)
    if bad is not None:
        return bad + f" (P must be {n_states} x {n_states} finite numbers)"
    cov = np.array(checked, dtype=np.float64)
    scale = np.sqrt(np.abs(np.outer(np.diag(cov), np.diag(cov))))
    if np.any(np.abs(cov - cov.T) > _SYMMETRY_RTOL * scale + np.finfo(np.float64).tiny):
        return "P is not symmetric"
    # positive definite up to rounding: a state with no process noise (a static antenna, an
    # error model with sigma_u = 0) has some variances at or near 0, legitimately
    floor = _DEFINITE_RTOL * float(np.max(np.diag(cov), initial=0.0))
    if np.min(np.linalg.eigvalsh(0.5 * (cov + cov.T)), initial=0.0) < -floor:
        return "P is not positive definite"
    adaptive = state.get("adaptive")
    if adaptive is not None and not isinstance(adaptive, dict):
        return "adaptive is neither an object nor null"
    return SavedState(
        time_s=float(time_s),  # type: ignore[arg-type]
        reference=(float(ref[0]), float(ref[1]), float(ref[2])),
        mean=mean,
        covariance=cov,
        adaptive=adaptive,
    )
