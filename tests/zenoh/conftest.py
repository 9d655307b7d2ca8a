"""Real service processes on loopback for the Zenoh tests.

Every process is started with ``--lifetime`` (it stops by itself even if the test run is
killed) on ports the kernel picked free, so several engineers' test runs do not clash.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator

import pytest

from pomsrl.carfollowing.env import CarFollowingConfig, CarFollowingEnv
from pomsrl.transport import launch

LIFETIME = "170"
"""Upper bound on any service's life (s): the whole suite stays under 3 minutes."""


def loopback() -> str:
    return f"tcp/127.0.0.1:{launch.free_port()}"


def start_monitor(
    *extra: str, endpoint: str | None = None, connect: tuple[str, ...] = (), prefix: tuple[str, ...] = ()
) -> launch.ServiceProcess:
    config = CarFollowingConfig()
    arguments = config.monitor_arguments()
    for peer in connect:
        arguments += ["--connect", peer]
    return launch.start("monitor", [*arguments, "--lifetime", LIFETIME, *extra], endpoint or loopback(), prefix=prefix)


def start_cosim(
    run: str,
    connect: tuple[str, ...],
    endpoint: str | None = None,
    prefix: tuple[str, ...] = (),
    extra: tuple[str, ...] = (),
) -> launch.ServiceProcess:
    arguments = ["cosim", "serve", "--run", run, "--lifetime", LIFETIME, *extra]
    for peer in connect:
        arguments += ["--connect", peer]
    return launch.start("cosim", arguments, endpoint or loopback(), prefix=prefix)


def remote_env(run: str, *services: launch.ServiceProcess, **options) -> CarFollowingEnv:
    return CarFollowingEnv(zenoh={"run": run, "connect": [s.endpoint for s in services], **options})


def new_run() -> str:
    return f"t{uuid.uuid4().hex[:10]}"


@pytest.fixture(scope="module")
def monitor() -> Iterator[launch.ServiceProcess]:
    service = start_monitor()
    yield service
    launch.stop(service)


@pytest.fixture(scope="module")
def cosim(monitor) -> Iterator[tuple[str, launch.ServiceProcess]]:
    run = new_run()
    service = start_cosim(run, (monitor.endpoint,))
    yield run, service
    launch.stop(service)
