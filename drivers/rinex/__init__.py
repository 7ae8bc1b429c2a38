"""RINEX observation and navigation files: GPS observation epochs and broadcast ephemerides.

Imported only when a RINEX session is opened (the daemon's other sources never load it).

* :mod:`.obs`: :class:`~.obs.ObsReader`, RINEX 2.10/2.11 and 3.0x observation files;
* :mod:`.nav`: :func:`~.nav.read_nav`, GPS navigation files (RINEX 2 ``N``, RINEX 3 mixed);
* :mod:`.text`: opening (gzip by magic bytes; Hatanaka refused by name), numbers, GPS time.
"""
