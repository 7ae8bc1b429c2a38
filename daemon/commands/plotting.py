"""Lazy access to matplotlib, an optional dependency (``pip install 'markovgps[plots]'``)."""

from __future__ import annotations

from typing import Any

from markovgps.core.errors import MarkovGpsError

INSTALL_HINT = (
    "plots need matplotlib, an optional extra: pip install 'markovgps[plots]' "
    "(or: .venv/bin/pip install matplotlib)"
)


class PlotsUnavailableError(MarkovGpsError):
    """matplotlib is not installed."""


def pyplot() -> Any:
    """matplotlib.pyplot with the non-interactive Agg backend, or PlotsUnavailableError."""
    try:
        import matplotlib
    except ImportError as exc:
        raise PlotsUnavailableError(INSTALL_HINT) from exc
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
