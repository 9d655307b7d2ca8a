"""The timing-dependent tests: replies within a timeout, watchdogs, signals to process trees, a
cluster. tests/conftest.py marks them ``serial`` and ``make pytest`` runs them alone, after the
others have run in parallel workers, so another worker's training cannot starve a monitor past
its reply timeout.

A module of its own, not a name in conftest.py: under pytest-xdist ``import conftest`` can
resolve to a sub-folder's conftest (tests/fmus/conftest.py) first.
"""

from __future__ import annotations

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
"""Folders and files, relative to tests/."""
