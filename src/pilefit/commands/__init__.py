"""Subcommands of the ``pilefit`` console command, one module each (see :mod:`pilefit.cli`)."""
