"""``python -m safetime_env`` is the ``safetime`` command."""

import sys

from .cli import main

sys.exit(main())
