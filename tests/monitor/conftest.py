"""Make the oracle helpers of this folder (pstl_reference, pstl_random) importable."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
