"""The command line: ``markovgps`` and its subcommands: ``run`` and the offline tools."""
