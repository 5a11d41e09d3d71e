"""The children `hil fly --vehicle crazyflie:...` starts: the gateway, and for crazyflie:emulated the CRTP emulator first."""

from __future__ import annotations

from typing import Any

from firmware_model.wire.ports import ports
from firmware_model.wire.vehicle_url import VehicleKind

GATEWAY_READY_PREFIX = "gateway: ready"
EMULATOR_READY_PREFIX = "emulate: ready"


def children_argv(opts: Any, emulator_zenoh_config: str | None) -> list[tuple[str, list[str], str, str]]:
    """Return (name, argv, log file name, ready prefix) of each child, in start order, for a crazyflie target."""
    from hil.child_process import hil_argv

    target = opts.target
    out = []
    uri = target.url
    if target.kind is VehicleKind.CRAZYFLIE_EMULATED:
        argv = hil_argv("emulate", "--face", "crtp", "--instance", str(opts.instance), "--controller", opts.controller,
                        "--mocap", opts.mocap)
        if opts.profile:
            argv += ["--profile", opts.profile]
        if emulator_zenoh_config:
            argv += ["--zenoh-config", emulator_zenoh_config]
        out.append(("the emulated Crazyflie (CRTP)", argv, "emulator.log", EMULATOR_READY_PREFIX))
        uri = ports(opts.instance).crtp_uri
    argv = hil_argv("gateway", "--crazyflie", uri, "--instance", str(opts.instance), "--mocap", opts.mocap)
    if opts.profile:
        argv += ["--profile", opts.profile]
    if opts.signing_key:
        argv += ["--signing-key", opts.signing_key]
    out.append(("the Crazyflie gateway", argv, "gateway.log", GATEWAY_READY_PREFIX))
    return out
