"""``python -m jamjax``: the command line (``jamjax.apps.cli``)."""

from .apps.cli import run

run()
