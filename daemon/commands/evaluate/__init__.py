"""``markovgps evaluate``: a session's raw, filtered and smoothed fixes scored against a truth."""
