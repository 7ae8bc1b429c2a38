"""GPS single-point positioning from code pseudoranges and Doppler (numpy only, no I/O).

* :mod:`.types`: the inputs (ephemeris, ION/UTC, observations), whatever the receiver format;
* :mod:`.constants`: IS-GPS-200's constants;
* :mod:`.ephemeris`: broadcast ephemeris -> satellite position, velocity, clock; the store
  and the selection of an ephemeris for a time;
* :mod:`.atmosphere`: Klobuchar ionosphere, Saastamoinen troposphere;
* :mod:`.spp`: weighted least squares, DOPs, covariance, RAIM, Doppler velocity.
"""
