"""Session-wide test settings.

``tests/oracles/`` (references written from the definitions, independent of the code under
test) is put on ``sys.path`` so that tests of every package can import them.

Tests whose outcome depends on timing (replies within a timeout, watchdogs, signals to
process trees, a cluster) carry the ``serial`` mark (:data:`SERIAL`): ``make pytest`` runs
the others in parallel workers (pytest-xdist) and these afterwards, alone, so another
worker's training cannot starve a monitor past its reply timeout.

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

TESTS = Path(__file__).parent
sys.path.insert(0, str(TESTS / "oracles"))

SERIAL = (
    "zenoh",
    "app/test_broken_pipe.py",
    "app/test_command_defaults.py",
    "app/test_compare_signals.py",
    "app/test_fmu_watchdog.py",
    "app/test_ray_executor.py",
    "app/test_train_signals.py",
    "tasks/test_task_from_files.py",
)
"""Folders and files (relative to tests/) of the timing-dependent tests."""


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
