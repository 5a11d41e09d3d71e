"""The ready line a long-running child prints on stdout once it serves: ``<command>: ready <details>``.

Whoever starts `hil emulate`, `hil bridge` or `hil gateway` (`hil fly`, ``hil.testing``, tests,
benchmarks) waits for a line starting with the prefix; the details after it (ports, ids) are for
a human and may grow.
"""

from __future__ import annotations

EMULATE_READY = "emulate: ready"
BRIDGE_READY = "bridge: ready"
GATEWAY_READY = "gateway: ready"
