"""Instances stop at 39 (issue 14): from 40 on PX4 SITL's ports collide (14540+40 is instance 0's 14580)."""

from __future__ import annotations

import pytest

from firmware_model.wire.ports import MAX_INSTANCE, ports
from hil.cli import main

pytestmark = pytest.mark.unit


def test_every_allowed_instance_has_ports_no_other_instance_uses():
    seen: dict[int, tuple[int, str]] = {}
    for n in range(MAX_INSTANCE + 1):
        p = ports(n)
        for name in ("api_target", "api_local", "gcs_local", "crtp", "fabric_host", "fabric_emulator"):
            port = getattr(p, name)
            assert seen.setdefault(port, (n, name)) == (n, name), f"instance {n} {name} {port} is {seen[port]}"


@pytest.mark.parametrize("argv", [
    ["emulate", "--instance", "40"],
    ["bridge", "--instance", "45"],
    ["fly", "S2-T4", "--vehicle", "emulated", "--instance", "40"],
])
def test_instance_40_and_up_is_refused_with_exit_2(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --instance") and "0..39" in err and err.count("\n") == 1
