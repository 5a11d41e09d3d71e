"""`hil fly --lag-switch`: the windowed DTW lag switches the vehicle's controller in flight (vehicle core, lockstep)."""

import math
import threading

import pytest
from core_flight import CoreFlight

from firmware_model.options import Controller
from firmware_model.wire.px4 import Px4Mode
from hil.cli import main
from hil.fly.lag_switch import SWITCH_ORDER, LagMonitor


@pytest.mark.sim
def test_lag_above_the_threshold_switches_the_controller_in_flight():
    # 5 s of 1 Hz kicks: pid lags them by ~0.5 s, so the first full 3 s window switches. The monitor is fed as
    # `hil fly` feeds it (replay time, reference, measured position at 30 Hz); the vehicle core flies them
    # in lockstep and takes the switch over PARAM_SET CF_CONTROLLER, in flight.
    flight = CoreFlight("pid")
    flight.take_off()
    hover = flight.position()
    monitor = LagMonitor(0.3, "pid", SWITCH_ORDER, fps=30.0)
    said: list[str] = []
    flight.offboard(hover)
    controllers = []
    for k in range(150):
        t = k / 30.0
        ref = (hover[0] + 0.03 * math.sin(2 * math.pi * t), hover[1],
               hover[2] + 0.03 * (1 - math.cos(2 * math.pi * t)))
        flight.setpoint(ref)
        flight.run(1 / 30.0)
        monitor.feed(t, ref, flight.position(), flight, said.append)
        for th in threading.enumerate():  # the PARAM_SET handshake runs in a thread: the vehicle waits for it
            if th.name == "lag-switch":
                th.join(10.0)
        controllers.append(flight.core.stack.controller)
    assert said and said[0].startswith("fly: lag switch at t=") and "pid -> mellinger" in said[0], said
    first = monitor.as_metrics()["switches"][0]
    assert first["from_controller"] == "pid" and first["to_controller"] == "mellinger"
    assert first["t"] >= 2.9 and max(v for v in (first["lag_x"], first["lag_z"]) if v is not None) > 0.3
    switched = controllers.index("mellinger")
    assert set(controllers[:switched]) == {"pid"} and set(controllers[switched:]) == {"mellinger"}
    assert flight.core.params.get("CF_CONTROLLER") == list(Controller).index(Controller.MELLINGER)
    assert flight.core.commander.mode is Px4Mode.OFFBOARD and monitor.as_metrics()["failed"] == []


@pytest.mark.unit
def test_a_vehicle_that_cannot_switch_is_refused_exit_2(tmp_path, capsys):
    rc = main(["fly", "S2-T4", "--vehicle", "udpin:127.0.0.1:14999", "--lag-switch", "0.3",
               "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--lag-switch" in err[0] and "cannot switch" in err[0]
    assert not (tmp_path / "r").exists()
