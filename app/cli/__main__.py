"""``python -m app.cli``: the ``resonance`` command."""

import sys

from app.cli import main

sys.exit(main())
