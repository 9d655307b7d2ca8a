"""``python -m pomsrl`` runs the command line."""

import sys

from pomsrl.app.cli import main

sys.exit(main())
