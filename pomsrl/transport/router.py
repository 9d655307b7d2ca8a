"""``pomsrl router``: a Zenoh router in a Python process, for setups where peers cannot reach
each other directly (several machines, NAT, firewalls). No ``zenohd`` binary is needed: a
session opened in ``router`` mode routes for every peer connected to it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace

from pomsrl.transport.service import ServiceLoop
from pomsrl.transport.session import ZenohSettings, build_config


def serve(settings: ZenohSettings, lifetime_s: float | None = None, ready: Callable[[str], None] | None = None) -> None:
    """Route until SIGTERM/SIGINT or the lifetime ends.

    :param ready: called once routing, with where the router listens (see ServiceLoop.run).
    """
    config = build_config(replace(settings, role="router"))
    config.insert_json5("mode", json.dumps("router"))
    ServiceLoop(config, lambda key, payload: None).run(lifetime_s=lifetime_s, ready=ready)
