"""``python -m itogen``: the ``itogen`` command."""

import sys

from itogen.runtime.cli import main

sys.exit(main())
