"""``python -m ctem``: the same as the ``ctem`` command."""

from ctem.cli import run

run()
