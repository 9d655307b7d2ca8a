"""Session-wide test settings.

``tests/oracles/`` (references written from the definitions, independent of the code under
test) is put on ``sys.path`` so that tests of every package can import them.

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

sys.path.insert(0, str(Path(__file__).parent / "oracles"))


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    status = getattr(config, "_pomsrl_exit_status", None)
    if status is not None:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(int(status))


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    session.config._pomsrl_exit_status = exitstatus  # type: ignore[attr-defined]
