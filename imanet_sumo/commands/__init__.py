"""One module per ``imanet-sumo`` subcommand (see :mod:`imanet_sumo.cli`)."""
