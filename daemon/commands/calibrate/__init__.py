"""``markovgps calibrate``: the error analysis of a static session and its plots."""
