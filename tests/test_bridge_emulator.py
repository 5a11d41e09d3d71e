"""End to end: `hil emulate --mocap zenoh` flies only on what `hil bridge` sends it, as PX4 on vision.

One instance from the ``instance`` fixture: its PX4 SITL ports, and its zenoh fabric port (the
emulator's virtual mocap listens, the bridge connects).
"""

import os
import selectors
import signal
import subprocess
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from firmware_model.wire.frames import ned_to_zup  # noqa: E402
from firmware_model.wire.ports import ports  # noqa: E402
from firmware_model.wire.px4 import Px4Mode  # noqa: E402
from firmware_model.wire.ready import EMULATE_READY  # noqa: E402
from firmware_model.wire.zenoh_session import loopback_config_text  # noqa: E402
from hil.fly.children import emulator_argv, spawn_bridge  # noqa: E402

pytestmark = pytest.mark.integration

VISION = mavutil.mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION
ACCEPTED = mavutil.mavlink.MAV_RESULT_ACCEPTED


def start_emulator(cfg, n, lockstep: bool = False):
    cmd = emulator_argv(instance=n, mocap="zenoh", zenoh_config=cfg, lockstep=lockstep)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + 60  # a cold numba cache compiles first
    while time.monotonic() < deadline:
        if sel.select(timeout=0.2):
            line = proc.stdout.readline()
            if line.startswith(EMULATE_READY):
                return proc
            if not line:
                break
    proc.kill()
    raise AssertionError(f"emulator not ready: {proc.communicate()[1]}")


def stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


class Vehicle:
    def __init__(self, n):
        self.n = n
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports(n).api_target}", source_system=245, source_component=190)
        assert self.conn.wait_heartbeat(timeout=10) is not None
        self.conn.target_system, self.conn.target_component = 1 + n, 1

    def wait(self, kind, pred, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type=kind, blocking=True, timeout=0.1)
            if m is not None and m.get_srcSystem() == 1 + self.n and pred(m):
                return m
        return None

    def vision_healthy(self, m):
        return bool(m.onboard_control_sensors_health & m.onboard_control_sensors_enabled & VISION)

    def stream_setpoint(self, ned, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.send_setpoint(ned)
            time.sleep(0.05)

    def send_setpoint(self, ned):
        self.conn.mav.set_position_target_local_ned_send(0, 1 + self.n, 1, 1, 2552, *ned, 0, 0, 0, 0, 0, 0, 0, 0)

    def fly_until(self, ned, pred, timeout, kind="LOCAL_POSITION_NED"):
        """Keep streaming the setpoint (20 Hz) while reading ``kind`` messages until pred holds."""
        deadline = time.monotonic() + timeout
        next_sp = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_sp:
                self.send_setpoint(ned)
                next_sp = time.monotonic() + 0.05
            m = self.conn.recv_match(type=kind, blocking=True, timeout=0.05)
            if m is not None and m.get_srcSystem() == 1 + self.n and pred(m):
                return m
        return None

    def command(self, cmd, *params):
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1 + self.n, 1, cmd, 0, *p)
        ack = self.wait("COMMAND_ACK", lambda m: m.command == cmd, 3.0)
        return None if ack is None else ack.result

    def set_mode(self, mode):
        main, sub = mode.value
        return self.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)


@pytest.fixture
def configs(tmp_path, instance):
    zport = ports(instance).fabric_host
    emu = tmp_path / "emulator.json5"
    emu.write_text(loopback_config_text(listen=[f"tcp/127.0.0.1:{zport}"]))
    br = tmp_path / "bridge.json5"
    br.write_text(loopback_config_text(connect=[f"tcp/127.0.0.1:{zport}"]))
    return str(emu), str(br)


def test_offboard_is_refused_without_the_bridge_and_flies_on_bridged_mocap_with_it(configs, instance):
    emu_cfg, bridge_cfg = configs
    emu = start_emulator(emu_cfg, instance)
    bridge = None
    try:
        v = Vehicle(instance)
        # 1. no bridge: the virtual mocap publishes, but nothing reaches the vehicle over MAVLink
        status = v.wait("SYS_STATUS", lambda m: True, 3.0)
        assert status is not None and not v.vision_healthy(status)
        v.stream_setpoint((0.0, 0.0, -0.5), 1.2)
        assert v.set_mode(Px4Mode.OFFBOARD) != ACCEPTED
        # 2. the bridge: vision position becomes healthy, offboard is accepted, the vehicle flies
        bridge = spawn_bridge(instance=instance, zenoh_config=bridge_cfg)
        assert v.wait("SYS_STATUS", v.vision_healthy, 10.0) is not None, "vision never healthy with the bridge"
        here = v.wait("LOCAL_POSITION_NED", lambda m: True, 3.0)
        assert here is not None
        target = (here.x, here.y, here.z - 0.5)  # 0.5 m up
        v.stream_setpoint(target, 1.2)
        assert v.set_mode(Px4Mode.OFFBOARD) == ACCEPTED
        assert v.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
        pos = v.fly_until(target, lambda m: abs(m.z - target[2]) < 0.05, 8.0)
        assert pos is not None, "did not climb to the setpoint on bridged mocap"
        assert ned_to_zup(pos.x, pos.y, pos.z)[2] == pytest.approx(ned_to_zup(*target)[2], abs=0.05)
        # still in OFFBOARD (no failsafe): heartbeats stamped after the climb say so
        t_climbed = time.monotonic()
        hbs = []
        v.fly_until(target, lambda m: m.get_srcComponent() == 1 and hbs.append(m), 1.5, kind="HEARTBEAT")
        assert hbs and time.monotonic() - t_climbed >= 1.4
        assert Px4Mode.from_custom_mode(hbs[-1].custom_mode) is Px4Mode.OFFBOARD
        # 3. the bridge stops: the vehicle's vision position goes unhealthy again
        assert bridge.stop() == 0
        bridge = None
        assert v.wait("SYS_STATUS", lambda m: not v.vision_healthy(m), 3.0) is not None
    finally:
        if bridge is not None:
            bridge.stop()
        stop(emu)


def test_in_lockstep_a_stopped_bridge_stops_vehicle_time_instead_of_starving_its_estimator(configs, instance):
    """The bridge is in the vehicle's loop: `hil emulate --lockstep` waits for its estimates as for the host's
    setpoints (firmware_model.px4.lockstep VISION_LEAD_S), so a bridge stopped for 1 s of wall time (as a
    starved process is) costs no vehicle time and no estimate."""
    from firmware_model.px4.lockstep import VISION_LEAD_S

    emu_cfg, bridge_cfg = configs
    emu = start_emulator(emu_cfg, instance, lockstep=True)
    bridge = spawn_bridge(instance=instance, zenoh_config=bridge_cfg)
    try:
        v = Vehicle(instance)
        assert v.wait("SYS_STATUS", v.vision_healthy, 10.0) is not None, "vision never healthy with the bridge"
        before = v.wait("LOCAL_POSITION_NED", lambda m: True, 3.0)
        os.kill(bridge.pid, signal.SIGSTOP)
        try:
            time.sleep(1.0)
            v.conn.port.setblocking(False)  # drop what the vehicle said while the bridge stood: read it afresh
            while v.conn.recv_match(blocking=False) is not None:
                pass
            held = v.wait("LOCAL_POSITION_NED", lambda m: True, 3.0)
        finally:
            os.kill(bridge.pid, signal.SIGCONT)
        status = v.wait("SYS_STATUS", lambda m: True, 3.0)
    finally:
        bridge.stop()
        stop(emu)
    assert before is not None and held is not None and status is not None
    # 1 s of wall time went by; vehicle time moved on at most its lead past the last estimate (and a frame)
    assert (held.time_boot_ms - before.time_boot_ms) / 1000.0 < VISION_LEAD_S + 0.1
    assert v.vision_healthy(status)
