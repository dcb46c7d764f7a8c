"""``python -m bilateral`` is the ``bilateral`` command."""

import sys

from .cli import main

sys.exit(main())
