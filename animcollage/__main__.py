"""``python -m animcollage``: see :mod:`animcollage.cli`."""

import sys

from .cli import main

sys.exit(main())
