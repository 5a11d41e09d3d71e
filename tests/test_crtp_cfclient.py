"""What cfclient 2026.8 asks the Crazyflie for, done through unmodified cflib over the emulator's UDP CRTP link.

cfclient is not a dependency of the project: the requests below are its own, read from cfclient 2026.8.1's
sources (its main window, FlightTab, ConsoleTab, About dialog and bundled log configurations) and replayed
with cflib's Crazyflie object, the one cfclient drives. The values
are checked against the emulated vehicle's own state (the server runs in this process).
The param-selection sequence (default value, stored state, set, store) is tests/test_crtp_param_misc.py's.
"""

from __future__ import annotations

import queue
import threading
import time

import pytest
from crtp_support import connect, crtp_server

from firmware_model.crazyflie.controllers import pid
from firmware_model.crtp.names import FIRMWARE_REVISION0, FIRMWARE_REVISION1

pytestmark = pytest.mark.integration

SPEED = 4.0  # vehicle seconds per wall second
WAIT_S = 10.0  # wall seconds: bound on any condition below
# cfclient's bundled log configurations (PID_tuning, PID_tuning_components, stabilizer): every variable named
PID_TUNING_VARS = ("controller.pitch", "controller.pitchRate", "controller.roll", "controller.rollRate",
                   "controller.yaw", "controller.yawRate", "gyro.x", "gyro.y", "gyro.z", "posCtl.targetVX",
                   "posCtl.targetVY", "posCtl.targetVZ", "posCtl.targetX", "posCtl.targetY", "posCtl.targetZ",
                   "stabilizer.pitch", "stabilizer.roll", "stabilizer.yaw", "stateEstimate.pitch",
                   "stateEstimate.roll", "stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz", "stateEstimate.x",
                   "stateEstimate.y", "stateEstimate.yaw", "stateEstimate.z")
# FlightTab._update_flight_commander and _set_available_decks, LEDRingTab: deck flags read with int(values[...])
FLIGHT_TAB_DECKS = ("bcFlow", "bcFlow2", "bcLighthouse4", "bcLoco", "bcDWM1000", "bcZRanger", "bcZRanger2",
                    "bcLedRing")


@pytest.fixture(scope="module")
def link(module_instance, tmp_path_factory):
    """One emulator (a Flow deck v2 declared: cfclient's command-based flight needs a positioning deck) and one
    cflib connection, its console text collected."""
    with crtp_server(module_instance, speed=SPEED, decks=("flow2",)) as server:
        scf = connect(f"udp://127.0.0.1:{19850 + module_instance}", str(tmp_path_factory.mktemp("cache")))
        console: queue.Queue[str] = queue.Queue()
        scf.cf.console.receivedChar.add_callback(console.put)
        try:
            scf.wait_for_params()
            yield scf.cf, server.vehicle, console
        finally:
            scf.close_link()


def _log_block(cf, name: str, variables: tuple[str, ...], period_ms: int):
    """Start a cfclient-style log block; return (queue of data dicts, the LogConfig), failing on a refusal."""
    from cflib.crazyflie.log import LogConfig

    lg = LogConfig(name, period_ms)
    for v in variables:
        lg.add_variable(v)
    data: queue.Queue[dict] = queue.Queue()
    errors: list[str] = []
    lg.data_received_cb.add_callback(lambda ts, d, conf: data.put(d))
    lg.error_cb.add_callback(lambda conf, msg: errors.append(msg))
    cf.log.add_config(lg)
    assert lg.valid, f"{name}: cflib refused the block (a variable not in the TOC)"
    lg.start()
    first = data.get(timeout=WAIT_S)
    assert not errors, f"{name}: {errors}"
    return data, lg, first


def _until(data: queue.Queue, cond, what: str) -> dict:
    """Return the first logged dict satisfying ``cond``, failing after WAIT_S."""
    end = time.monotonic() + WAIT_S
    while time.monotonic() < end:
        try:
            d = data.get(timeout=max(0.0, end - time.monotonic()))
        except queue.Empty:
            break
        if cond(d):
            return d
    raise AssertionError(f"never logged: {what}")


def _console_until(console: queue.Queue, text: str) -> str:
    """Return the console text received up to and including ``text``, failing after WAIT_S."""
    got = ""
    end = time.monotonic() + WAIT_S
    while text not in got:
        try:
            got += console.get(timeout=max(0.0, end - time.monotonic()))
        except queue.Empty:
            raise AssertionError(f"console never said {text!r}; got {got!r}") from None
    return got


def _set(cf, name: str, value: str) -> None:
    done = threading.Event()
    group, short = name.split(".")
    cb = lambda *_: done.set()  # noqa: E731
    cf.param.add_update_callback(group=group, name=short, cb=cb)
    cf.param.set_value(name, value)
    assert done.wait(WAIT_S), f"no answer to set_value({name})"
    cf.param.remove_update_callback(group=group, name=short, cb=cb)


def test_cfclient_connect_blocks_start_and_the_about_dialog_params_read(link):
    cf, vehicle, _ = link
    _, battery, first = _log_block(cf, "Battery", ("pm.vbat", "pm.state"), 1000)  # main.py
    assert first["pm.vbat"] == pytest.approx(vehicle.log_state.vbat, abs=0.01)
    battery.delete()
    for i in range(0, len(PID_TUNING_VARS), 6):  # each bundled config holds at most 6 floats
        chunk = PID_TUNING_VARS[i:i + 6]
        _, lg, first = _log_block(cf, f"pid{i}", chunk, 100)
        assert set(first) == set(chunk)
        lg.delete()
    values = cf.param.values
    decks = {d: int(values["deck"][d]) for d in FLIGHT_TAB_DECKS}
    assert decks == {d: int(vehicle.decks.flag(d)) for d in FLIGHT_TAB_DECKS}
    assert decks["bcFlow2"] == 1  # the profile's flow2: cfclient enables its command-based flight
    # about.py: "%08x%04x" of revision0/revision1, "(MODIFIED)" when modified; the sensors it lists
    rev = f"{int(values['firmware']['revision0']):08x}{int(values['firmware']['revision1']):04x}"
    assert rev == f"{FIRMWARE_REVISION0:08x}{FIRMWARE_REVISION1:04x}" == "2a18fc299d7b"
    assert int(values["firmware"]["modified"]) == 1
    assert {k: float(v) for k, v in values["imu_sensors"].items()} == {
        "BMP3XX": 0.0, "imuPhi": 0.0, "imuTheta": 0.0, "imuPsi": 0.0}  # no barometer modelled


def test_flight_tab_take_off_shows_posctl_targets_and_motor_bars_then_land_stops_them(link):
    cf, vehicle, console = link
    motors = ("stabilizer.thrust", "motor.m1", "motor.m2", "motor.m3", "motor.m4", "sys.canfly", "supervisor.info")
    bars, bars_lg, _ = _log_block(cf, "Motors", motors, 100)  # FlightTab._connected, ui_update_period 100 ms
    pos, pos_lg, _ = _log_block(cf, "Position_z", ("posCtl.targetZ", "posCtl.targetVZ", "stateEstimate.z",
                                                  "posCtl.bodyX", "gyro.z"), 50)
    try:
        _set(cf, "commander.enHighLevel", "1")  # FlightTab._flight_command(TAKE_OFF)
        cf.high_level_commander.takeoff(0.5, 1.0)
        hover = _until(pos, lambda d: d["stateEstimate.z"] > 0.45, "stateEstimate.z above 0.45 m")
        assert hover["posCtl.targetZ"] == pytest.approx(0.5, abs=0.02)  # the planner's goal, not the estimate
        s = vehicle.sim.controller_memory()
        assert s[pid.S_DES_Z] == pytest.approx(0.5, abs=0.02)  # what the kernel's position PID was asked
        assert hover["posCtl.bodyX"] == pytest.approx(vehicle.sim.estimate().pos[0], abs=0.02)
        flying = _until(bars, lambda d: (d["supervisor.info"] >> 4) & 1, "supervisor.info isFlying")
        assert all(flying[f"motor.m{i}"] > 20000 for i in range(1, 5))  # the bars cfclient draws
        _set(cf, "health.startPropTest", "1")  # ConsoleTab's button, while flying: refused
        said = _console_until(console, "refused while flying")
        assert "HEALTH: emulator: test refused while flying" in said
        cf.high_level_commander.land(0.0, 1.0)
        _until(bars, lambda d: not (d["supervisor.info"] >> 4) & 1 and d["motor.m1"] == 0,
               "landed with motor.m1 0 (the bars drop when the motors stop)")
    finally:
        bars_lg.delete()
        pos_lg.delete()


def test_console_buttons_dump_the_threads_and_run_the_health_tests(link):
    cf, vehicle, console = link
    health, lg, _ = _log_block(cf, "health", ("health.motorPass", "health.motorTestCount", "health.batterySag",
                                              "health.batteryPass", "motor.m1"), 10)
    try:
        _set(cf, "system.taskDump", "1")
        dump = _console_until(console, "crtp-server")  # the emulator's loop thread, by its Python name
        assert "SYSLOAD: Task dump" in dump and "SYSLOAD: Load\tStack left\tName" in dump
        _set(cf, "health.startPropTest", "1")
        _until(health, lambda d: d["motor.m1"] == 0xFFFF, "motor.m1 at the test PWM 0xFFFF")
        done = _until(health, lambda d: d["health.motorPass"] == 0x80, "motorPass 0x80 (finished, no threshold)")
        assert done["health.motorTestCount"] == 1
        text = _console_until(console, "Propeller test on M4. No threshold set.")
        assert "HEALTH: Acc noise floor variance" in text and "HEALTH: Motor M4 variance X+Y: 0.00" in text
        _set(cf, "health.startBatTest", "1")
        ok = _until(health, lambda d: d["health.batteryPass"] == 1, "batteryPass 1")
        assert 0.0 < ok["health.batterySag"] < 0.70  # the battery model's sag under four motors at 40000
        assert ok["health.batterySag"] == pytest.approx(vehicle.health.battery_sag, abs=1e-6)
        assert "[OK]" in _console_until(console, "[OK]")
        _set(cf, "system.assertInfo", "1")  # the console tab's "Assert info" (a KeyError before)
        assert "No assert information found" in _console_until(console, "No assert information found")
        _set(cf, "system.storageStats", "1")  # its "Storage stats": the persistent values stored so far
        stored = len(vehicle.params.stored)
        assert f"Used storage: {stored} item stored" in _console_until(console, "item stored")
    finally:
        lg.delete()
