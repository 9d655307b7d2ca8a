"""The timing-dependent tests named in tests/timing_dependent.py exist and carry the ``serial`` mark, so a
renamed file cannot drop out of the part ``make pytest`` runs alone."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from timing_dependent import SERIAL

TESTS = Path(__file__).parent


def test_every_serial_path_exists_and_its_tests_are_collected_as_serial():
    missing = [path for path in SERIAL if not (TESTS / path).exists()]
    assert not missing, f"tests/timing_dependent.py SERIAL names paths that do not exist: {missing}"
    named = [f"tests/{path}" for path in SERIAL]
    listed = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-m", "serial", "-p", "no:cacheprovider", *named],
        cwd=TESTS.parent,
        capture_output=True,
        text=True,
        timeout=120,
    )
    collected = [line for line in listed.stdout.splitlines() if "::" in line]
    assert listed.returncode == 0, listed.stdout[-2000:]
    for path in named:
        assert any(line.startswith(path) for line in collected), f"no serial test collected from {path}"
