"""One module per `hil` subcommand; see `hil.cli`."""
