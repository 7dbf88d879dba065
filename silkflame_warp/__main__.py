"""``python -m silkflame_warp`` runs the ``silkflame`` command line."""

import sys

from .cli import main

sys.exit(main())
