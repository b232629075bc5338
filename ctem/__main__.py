"""``python -m ctem``: the same as the ``ctem`` command."""

from ctem.entry import run

run()
