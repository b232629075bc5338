"""``python -m ctem``: the same as the ``ctem`` command."""

import sys

from ctem.cli import main

sys.exit(main())
