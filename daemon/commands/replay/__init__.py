"""``markovgps replay``: the daemon's filter over a recorded session, without sockets."""
