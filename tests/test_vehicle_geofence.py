"""The vehicle's own geofence (issue 14): PX4's GF_* parameters and the lab box of `hil emulate --profile`.

Before: the emulated vehicle had no geofence: a setpoint at x = 1000 m sent straight to it flew
8.5 m and kept going. The core is driven as the vehicle loop drives it (stack time, commander
ticks every 5 ms); the end-to-end test flies the real emulator over UDP.
"""

from __future__ import annotations

import math
import os
import time

import pytest

os.environ["MAVLINK20"] = "1"
from emulate_harness import command, connect, send_setpoint, set_mode, start_emulator, wait_for  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from firmware_model.px4.commander import OffboardSetpoint  # noqa: E402
from firmware_model.px4.core import CoreConfig, VehicleCore  # noqa: E402
from firmware_model.px4.geofence import FenceBox, VehicleFence  # noqa: E402
from firmware_model.wire.px4 import Px4Mode  # noqa: E402

M = mavutil.mavlink
LAB = FenceBox((-1.0, -1.0, 0.2), (1.0, 1.0, 2.0))


def _run(core: VehicleCore, seconds: float, sp=None) -> None:
    end = core.t + seconds
    while core.t < end - 1e-9:
        if sp is not None:
            core.offboard_setpoint(OffboardSetpoint(t=core.t, pos=sp, vel=None, acc=None, yaw=None, yaw_rate=None))
        core.stack.advance_to(core.t + 0.005)
        core.tick()


def _offboard_at(core: VehicleCore, pos=(0.0, 0.0, 1.0)) -> None:
    cmd = core.commander
    _run(core, 0.1)
    assert cmd.arm(core.t) == 0
    assert cmd.takeoff(math.nan) == 0
    _run(core, 4.0)
    _run(core, 0.3, pos)
    assert cmd.set_mode(Px4Mode.OFFBOARD, core.t) == 0
    _run(core, 1.0, pos)
    assert cmd.mode is Px4Mode.OFFBOARD and not cmd.landed


@pytest.mark.unit
def test_box_and_px4_cylinder_decide_what_is_outside():
    params = {"GF_ACTION": 2.0, "GF_MAX_HOR_DIST": 0.0, "GF_MAX_VER_DIST": 0.0}
    fence = VehicleFence(LAB, params.__getitem__, (0.0, 0.0, 0.0))
    assert fence.breach((0.5, -0.5, 1.0)) is None and fence.breach((0.0, 0.0, 0.0)) is None  # the floor is fine
    assert "x = 1000.00 m outside the lab fence -1..1 m" == fence.breach((1000.0, 0.0, 1.0))
    assert "above the lab fence" in fence.breach((0.0, 0.0, 2.5))
    assert fence.breach((math.nan, 0.0, 1.0)) == "position is not finite"
    params.update(GF_MAX_HOR_DIST=0.5)
    assert "beyond GF_MAX_HOR_DIST 0.5 m" in fence.breach((0.6, 0.0, 1.0))
    params.update(GF_ACTION=0.0)
    assert fence.breach((1000.0, 0.0, 1.0)) is None  # GF_ACTION 0: PX4 ignores the fence


@pytest.mark.unit
@pytest.mark.parametrize("action, mode", [(2, Px4Mode.HOLD), (5, Px4Mode.LAND), (3, Px4Mode.LAND)])
def test_a_setpoint_outside_is_refused_and_gf_action_holds_or_lands(action, mode):
    core = VehicleCore(CoreConfig(fence=LAB))
    core.params.set("GF_ACTION", float(action))
    _offboard_at(core)
    _run(core, 2.0, (1000.0, 0.0, 1.0))  # the attack of the issue, streamed
    est = core.stack.estimate().pos
    assert core.commander.mode is mode and core.commander.failsafe.startswith("geofence: setpoint refused")
    assert abs(est[0]) < 0.1  # it never went for x = 1000 m
    if mode is Px4Mode.LAND:
        _run(core, 5.0)
        assert core.commander.landed


@pytest.mark.unit
def test_gf_action_warning_refuses_the_setpoint_but_keeps_offboard():
    core = VehicleCore(CoreConfig(fence=LAB))
    core.params.set("GF_ACTION", 1.0)
    _offboard_at(core)
    core.commander.messages.clear()
    _run(core, 0.5, (1000.0, 0.0, 1.0))
    assert core.commander.mode is Px4Mode.OFFBOARD and abs(core.stack.estimate().pos[0]) < 0.1
    assert any("Geofence: setpoint refused" in text for _, text in core.commander.messages)


@pytest.mark.unit
def test_the_position_leaving_the_cylinder_triggers_gf_action():
    core = VehicleCore(CoreConfig())  # no lab box: PX4's parameters alone
    core.params.set("GF_MAX_VER_DIST", 1.5)
    _offboard_at(core)
    _run(core, 0.3, (0.0, 0.0, 1.4))
    core.params.set("GF_MAX_VER_DIST", 1.2)  # now the vehicle, not the setpoint, is outside
    _run(core, 0.5, (0.0, 0.0, 1.2))
    assert core.commander.mode is Px4Mode.HOLD and "beyond GF_MAX_VER_DIST" in core.commander.failsafe


class _SysStatus:
    """Catches what telemetry.send gives ``sys_status_send`` (present, enabled, health, ...)."""

    def sys_status_send(self, *args):
        self.present, self.enabled, self.health = args[:3]


def _sys_status(core: VehicleCore) -> _SysStatus:
    from firmware_model.px4 import telemetry

    out = _SysStatus()
    telemetry.send(out, M.MAVLINK_MSG_ID_SYS_STATUS, core.snapshot())  # type: ignore[arg-type]
    return out


@pytest.mark.unit
def test_sys_status_reports_the_geofence_healthy_inside_and_breached_outside():
    # MAVProxy's fence module said "fence breach" at connect: it reads a clear GEOFENCE health bit as one
    geofence = M.MAV_SYS_STATUS_GEOFENCE
    core = VehicleCore(CoreConfig())
    core.params.set("GF_MAX_VER_DIST", 1.5)
    st = _sys_status(core)
    assert st.present & st.enabled & st.health & geofence  # on the ground: inside
    _offboard_at(core)
    _run(core, 0.3, (0.0, 0.0, 1.4))
    assert _sys_status(core).health & geofence
    core.params.set("GF_MAX_VER_DIST", 1.2)  # the vehicle is now outside
    _run(core, 0.05, (0.0, 0.0, 1.4))
    st = _sys_status(core)
    assert st.present & st.enabled & geofence and not st.health & geofence
    core.params.set("GF_ACTION", 0)  # no geofence: present, not enabled, not healthy (nothing to be healthy)
    st = _sys_status(core)
    assert st.present & geofence and not st.enabled & geofence


@pytest.mark.integration
def test_hil_emulate_profile_gives_the_lab_fence_over_mavlink(tmp_path, instance):
    prof = tmp_path / "lab.toml"
    prof.write_text("[fence]\nmin = [-1.0, -1.0, 0.2]\nmax = [1.0, 1.0, 2.0]\n")
    emu = start_emulator(instance, "--profile", str(prof), speed=5.0)
    try:
        conn = connect(emu)
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert command(conn, M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == M.MAV_RESULT_ACCEPTED
        assert wait_for(conn, lambda m: m.custom_mode == Px4Mode.HOLD.custom_mode and m.base_mode & 128,
                        "HEARTBEAT", 10.0)
        for _ in range(5):
            send_setpoint(conn, 0.0, 0.0, -1.0)
        assert set_mode(conn, Px4Mode.OFFBOARD) == M.MAV_RESULT_ACCEPTED
        for _ in range(40):  # x = 1000 m north: refused; GF_ACTION 2 (PX4 default) holds
            send_setpoint(conn, 1000.0, 0.0, -1.0)
            text = wait_for(conn, lambda m: "eofence" in m.text, "STATUSTEXT", 0.02)
            if text is not None:
                break
        assert text is not None and "setpoint refused" in text.text
        hb = wait_for(conn, lambda m: m.custom_mode == Px4Mode.HOLD.custom_mode, "HEARTBEAT", 3.0)
        assert hb is not None
        pos = wait_for(conn, lambda m: True, "LOCAL_POSITION_NED", 2.0)
        assert abs(pos.x) < 0.2
        conn.close()
    finally:
        assert emu.stop() == 0


@pytest.mark.integration
def test_setpoint_fields_beyond_physical_bounds_are_ignored_with_a_warning(instance):
    emu = start_emulator(instance, speed=4.0)
    try:
        conn = connect(emu)
        conn.mav.set_position_target_local_ned_send(0, emu.sysid, 1, M.MAV_FRAME_LOCAL_NED, 2552,
                                                    0.0, 0.0, -1.0, 0, 0, 0, 0, 0, 0, 0, 0)  # fine: no warning
        conn.mav.set_position_target_local_ned_send(0, emu.sysid, 1, M.MAV_FRAME_LOCAL_NED, 2496,
                                                    0.0, 0.0, -1.0, 1e30, 0, 0, 0, 0, 0, 0, 0)
        text = wait_for(conn, lambda m: "Offboard:" in m.text, "STATUSTEXT", 2.0)
        assert text is not None and text.text == "Offboard: velocity beyond physical bounds, ignored"
        conn.close()
    finally:
        assert emu.stop() == 0


# Issue 21 item 1: the vehicle's fence acts on the takeoff too. Before, NAV_TAKEOFF to 3.5 m climbed
# through a 2 m ceiling, and `hil emulate` without --profile (as `hil fly --vehicle emulated` starts
# it) had no lab box at all, so `fly --correction` with dz = 3 climbed to 4.03 m.
@pytest.mark.sim
@pytest.mark.parametrize("how", ["mis_takeoff_alt", "amsl", "mode"])
def test_a_takeoff_above_the_ceiling_is_denied_and_the_vehicle_stays_down(how):
    core = VehicleCore(CoreConfig(fence=LAB))
    cmd = core.commander
    _run(core, 0.1)
    assert cmd.arm(core.t) == 0
    if how == "mis_takeoff_alt":
        core.params.set("MIS_TAKEOFF_ALT", 3.5)
        result = cmd.takeoff(math.nan)
    elif how == "amsl":
        result = cmd.takeoff(cmd.origin_amsl_m + 3.5)
    else:
        core.params.set("MIS_TAKEOFF_ALT", 3.5)
        result = cmd.set_mode(Px4Mode.TAKEOFF, core.t)
    assert result == M.MAV_RESULT_DENIED and cmd.mode is not Px4Mode.TAKEOFF
    assert any("Takeoff denied: target z = 3.50 m: geofence: z = 3.50 m above the lab fence's 2 m" in text
               for _, text in cmd.messages)
    _run(core, 2.0)
    assert core.stack.estimate().pos[2] < 0.1


@pytest.mark.sim
def test_a_takeoff_inside_the_fence_still_climbs():
    core = VehicleCore(CoreConfig(fence=LAB))
    _run(core, 0.1)
    assert core.commander.arm(core.t) == 0
    core.params.set("MIS_TAKEOFF_ALT", 1.5)
    assert core.commander.takeoff(math.nan) == 0
    _run(core, 6.0)
    assert abs(core.stack.estimate().pos[2] - 1.5) < 0.1


@pytest.mark.integration
def test_hil_emulate_without_a_profile_has_the_default_fence_and_denies_a_takeoff_through_it(instance):
    emu = start_emulator(instance, speed=5.0)
    try:
        conn = connect(emu)
        conn.mav.param_set_send(conn.target_system, 1, b"MIS_TAKEOFF_ALT", 3.5, M.MAV_PARAM_TYPE_REAL32)
        assert wait_for(conn, lambda m: m.param_id == "MIS_TAKEOFF_ALT" and abs(m.param_value - 3.5) < 1e-6,
                        "PARAM_VALUE", 3.0) is not None
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert command(conn, M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == M.MAV_RESULT_DENIED
        time.sleep(0.5)  # 2.5 vehicle s: a climb would show
        pos = wait_for(conn, lambda m: True, "LOCAL_POSITION_NED", 2.0)
        assert pos is not None and -pos.z < 0.1  # still on the floor
        conn.close()
    finally:
        assert emu.stop() == 0
