"""The exported ``.ssp`` is an ordinary output file: its mode follows the user's umask.

It is written to a temporary file first (so a failed export leaves no half archive), and
``mkstemp`` creates that file 0600; renamed as it was, the archive other tools and users
should read was private to its writer.
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest


def export_under_umask(out: Path, umask: int) -> int:
    """Run ``pomsrl scenario export-ssp`` under ``umask``; the permission bits of the archive."""
    result = subprocess.run(
        [sys.executable, "-m", "pomsrl", "scenario", "export-ssp", "car_following", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=lambda: os.umask(umask),
    )
    assert result.returncode == 0, result.stderr
    return stat.S_IMODE(out.stat().st_mode)


@pytest.mark.parametrize(
    ("umask", "mode"), [(0o022, 0o644), (0o002, 0o664), (0o077, 0o600)], ids=["umask022", "umask002", "umask077"]
)
def test_the_exported_ssp_file_has_the_mode_the_umask_gives(tmp_path, umask, mode) -> None:
    out = tmp_path / "car_following.ssp"
    assert oct(export_under_umask(out, umask)) == oct(mode)
