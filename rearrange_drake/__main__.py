"""``python -m rearrange_drake``: the ``rearrange`` command line."""

import sys

from .cli import main

sys.exit(main())
