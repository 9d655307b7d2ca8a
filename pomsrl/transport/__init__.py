"""Messages, key expressions and Zenoh sessions shared by the cosim, monitor and agent processes.

- :mod:`pomsrl.transport.protocol` — the binary message schema (documented in docs/protocol.md);
- :mod:`pomsrl.transport.keys` — the key expressions under ``pomsrl/<run>/<worker>/...``;
- :mod:`pomsrl.transport.session` — opening a Zenoh session from the project's config rules;
- :mod:`pomsrl.transport.service` — the loop both services share (queue, signals, liveliness);
- :mod:`pomsrl.transport.errors` — the error family.
"""
