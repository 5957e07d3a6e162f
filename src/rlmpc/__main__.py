"""``python -m rlmpc`` is the ``rlmpc`` command."""

import sys

from .cli import main

sys.exit(main())
