"""The supervisor says on the console what supervisor.c prints, and locks where the firmware locks.

cflib's examples end a low-level flight with a stop setpoint and notify_setpoint_stop ("to avoid timeout
and locking"), then close the link, and cflib's close_link sends one more legacy setpoint, thrust 0
(cflib/crazyflie/__init__.py). That takes the commander back to CRTP priority with nothing after it: while
the motors' 2 s "is flying" hysteresis runs, the 0.5 s watchdog levels out and the 2 s one sends
WarningLevelOut to ExceptFreeFall and Locked, which has no way out but a reboot (supervisor_state_machine.c:
WarningLevelOut has no transition to Landed). The firmware prints "Locked, reboot required"; so does the
emulator, which was silent before.
"""

from __future__ import annotations

import struct

import pytest

from firmware_model.crtp.packet import PORT_SETPOINT, PORT_SETPOINT_GENERIC, Packet
from firmware_model.crtp.vehicle import TICK_S, CrtpVehicle

pytestmark = pytest.mark.sim


def _run(v: CrtpVehicle, seconds: float, packet: Packet | None = None, every_s: float = 0.1) -> list[str]:
    lines: list[str] = []
    for k in range(int(round(seconds / TICK_S))):
        if packet is not None and k % int(round(every_s / TICK_S)) == 0:
            v.handle(packet)
        v.sim.step(int(TICK_S * 1000))
        lines += [pk.data.decode() for pk in v.tick() if pk.port == 0]
    return lines


def _land_like_a_cflib_example(close_link_setpoint: bool) -> tuple[CrtpVehicle, str]:
    v = CrtpVehicle()
    _run(v, 3.0, Packet(PORT_SETPOINT_GENERIC, 0, struct.pack("<Bffff", 7, 0.0, 0.0, 0.4, 0.0)))
    _run(v, 3.0, Packet(PORT_SETPOINT_GENERIC, 0, struct.pack("<Bffff", 7, 0.0, 0.0, 0.0, 0.0)))
    v.handle(Packet(PORT_SETPOINT_GENERIC, 0, b"\x00"))  # send_stop_setpoint
    v.handle(Packet(PORT_SETPOINT_GENERIC, 1, struct.pack("<BI", 0, 0)))  # send_notify_setpoint_stop
    out = _run(v, 0.1)
    if close_link_setpoint:
        v.handle(Packet(PORT_SETPOINT, 0, struct.pack("<fffH", 0.0, 0.0, 0.0, 0)))  # close_link's send_setpoint
    out += _run(v, 4.0)
    return v, "".join(out)


def test_the_closing_zero_setpoint_locks_the_supervisor_and_the_console_says_so():
    v, console = _land_like_a_cflib_example(close_link_setpoint=True)
    states = [new for _, _, new in v.supervisor.transitions]
    assert states[-3:] == ["WarningLevelOut", "ExceptFreeFall", "Locked"], states
    assert "SUP: free falling!\n" in console and console.endswith("SUP: Locked, reboot required\n"), console


def test_a_relaxed_commander_lands_without_locking():
    v, console = _land_like_a_cflib_example(close_link_setpoint=False)
    states = [new for _, _, new in v.supervisor.transitions]
    assert "Locked" not in states and states[-1] in ("Landed", "Reset", "PreFlChecksNotPassed", "PreFlChecksPassed",
                                                      "Arming", "ReadyToFly"), states
    assert "SUP:" not in console
