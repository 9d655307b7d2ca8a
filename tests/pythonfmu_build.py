"""Third-party FMUs for the tests: ``tests/cosim/third_party/<name>.py`` built by pythonfmu, a
tool other than ours (its command line, as a user of it would)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

THIRD_PARTY = Path(__file__).parent / "cosim" / "third_party"


def build_with_pythonfmu(name: str, out: Path) -> Path:
    """``third_party/<name>.py`` built into ``out/<name>.fmu`` by pythonfmu's command line."""
    pythonfmu = Path(sys.executable).parent / "pythonfmu"
    subprocess.run(
        [str(pythonfmu), "build", "-f", str(THIRD_PARTY / f"{name}.py"), "-d", str(out)],
        check=True,
        capture_output=True,
        text=True,
    )
    return out / f"{name}.fmu"
