"""The one exception hierarchy of markovgps.

It lives in core/ because core/ is the layer everything else may import.
Every error the package raises on purpose derives from :class:`MarkovGpsError`,
so a caller can catch ours without catching programming errors.
"""

from __future__ import annotations


class MarkovGpsError(Exception):
    """Base of every markovgps error."""


class ModelError(MarkovGpsError, ValueError):
    """Model parameters outside their domain (a negative sigma, a zero beta, ...)."""


class ConfigError(MarkovGpsError):
    """A configuration file or value is invalid (names the file, key and reason)."""


class DeviceError(MarkovGpsError):
    """A receiver or byte source cannot be opened, read or written."""


class UriError(MarkovGpsError):
    """A device URI names an unknown scheme or option, or a bad value."""


class ProtocolError(MarkovGpsError):
    """Bytes or a request that do not follow the protocol they claim."""


class DeviceLostError(DeviceError):
    """An open byte source lost its device (unplugged, EOF, connection reset).

    Reopening may help: the reconnecting wrapper in drivers/sources catches this.
    """


class EndOfSourceError(MarkovGpsError, EOFError):
    """A finite source (a replay) has delivered its last chunk; reopening will not help."""


class PositioningError(MarkovGpsError):
    """No position can be computed from the measurements given (too few usable satellites,
    no ephemeris, no GPS week, a diverging or failed solution); the message says which."""


class IntegrityError(PositioningError):
    """The residuals of a position fail the integrity (RAIM) test and no single satellite's
    exclusion repairs them."""
