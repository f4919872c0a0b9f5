"""The ``rtdst`` command line (typer + rich): the top of the stages, imported by nothing.

One module per command group: :mod:`~rtdst.cli.main` (init, records, modes, simulate, test,
compare, campaign, report, paper), :mod:`~rtdst.cli.lab` (``rtdst lab serve|ping``),
:mod:`~rtdst.cli.identify` (``rtdst identify``); :mod:`~rtdst.cli.common` holds what they
share (one-line errors, exit codes, ``--set``, output checks).
"""

from rtdst.cli.main import app

__all__ = ["app"]
