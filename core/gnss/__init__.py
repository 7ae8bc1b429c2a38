"""GPS single-point positioning from code pseudoranges and Doppler (numpy only, no I/O)."""
