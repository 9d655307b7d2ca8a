"""``python -m pomsrl`` runs the command line."""

import sys

from pomsrl.cli import main

sys.exit(main())
