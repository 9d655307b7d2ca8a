"""Make the oracle helpers of this folder importable and keep the kernel cache private."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
