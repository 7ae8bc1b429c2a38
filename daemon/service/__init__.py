"""The daemon: the gpsd-protocol service (device -> filter -> clients) and its sockets."""
