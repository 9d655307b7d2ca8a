"""Session-wide test settings.

``tests/oracles/`` (references written from the definitions, independent of the code under
test) is put on ``sys.path`` so that tests of every package can import them.

The timing-dependent tests listed in tests/timing_dependent.py carry the ``serial`` mark:
``make pytest`` runs the others in parallel workers (pytest-xdist) and these afterwards, alone.

pythonfmu's FMUs (tests/cosim/third_party) embed a Python interpreter in their binary, which
stays mapped after fmi2FreeInstance/dlclose. At interpreter shutdown its destructors race
with Zenoh's runtime threads from other tests and, now and then, corrupt the heap after every
test has passed (glibc aborts: exit 134). The process therefore leaves with pytest's own exit
status right after pytest has finished, skipping the interpreter's finalisation.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from timing_dependent import SERIAL

TESTS = Path(__file__).parent
sys.path.insert(0, str(TESTS / "oracles"))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    serial = [TESTS / path for path in SERIAL]
    for item in items:
        if any(item.path == path or path in item.path.parents for path in serial):
            item.add_marker(pytest.mark.serial)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    status = getattr(config, "_pomsrl_exit_status", None)
    if status is not None:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(int(status))


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    session.config._pomsrl_exit_status = exitstatus  # type: ignore[attr-defined]
