"""The runtime separation guard of `hil fly --session`, in a real session: a vehicle whose next setpoint would
come within min_m of another vehicle keeps its last safe one, says so once, and flies on when the way is clear.

The vehicle is the emulated one in this process over an in-memory MAVLink link (tests/memory_link.py, in
lockstep); the other vehicle of the fleet is a member whose latest setpoint the test puts on the board: it
stands in the first one's path.
"""

from __future__ import annotations

import io
import math
import sys

import pytest
from memory_link import URL, in_process_vehicle

from firmware_model.px4.vehicle import VehicleConfig
from hil.fly.flight import FlyOptions, fly
from hil.fly.multi import Fleet

pytestmark = pytest.mark.sim

MIN_M = 0.2
OBSTACLE = (0.45, 0.0, 1.0)  # m, lab: the other vehicle hovers here, 0.45 m down the first one's path


def _there_and_back(directory) -> str:
    """Write 4 s out along x to 0.4 m and back (lab speed <= 0.35 m/s) as trajectory CSV v1; return its path."""
    fps = 30
    n = 4 * fps
    xs = [0.4 * math.sin(math.pi * k / n) ** 2 for k in range(n + 1)]
    path = directory / "reach.csv"
    path.write_text("# kickflight-trajectory v1\n# id: reach\n# fps: 30\n# source: test\nt,x,z\n"
                    + "\n".join(f"{k / fps:.6f},{x:.6f},0.000000" for k, x in enumerate(xs)) + "\n")
    return str(path)


def test_a_vehicle_whose_setpoint_would_come_too_close_holds_its_last_safe_one(monkeypatch, tmp_path):
    log = io.StringIO()
    fleet = Fleet(["reach", "other"], MIN_M, stream=log)
    other = fleet.members["other"]
    fleet.board.put(1, 0, OBSTACLE)
    other.settled()  # it hovers already: the common start waits for "reach" alone
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    with in_process_vehicle(monkeypatch, VehicleConfig(speed=5.0)):
        result = fly(FlyOptions(traj=_there_and_back(tmp_path), vehicle=URL, out=str(tmp_path / "run")),
                     fleet=fleet.members["reach"])
    assert result.outcome.completed, result.outcome.reason
    hold = fleet.members["reach"].hold
    assert hold.episodes == 1 and hold.setpoints > 10
    said = [ln for ln in log.getvalue().splitlines() if "separation:" in ln]
    assert len(said) == 2 and "holds its last safe setpoint" in said[0] and "released" in said[1]
    assert said[0].startswith("[reach] fly: separation: reach holds")
    asked = result.outcome.asked
    assert min(math.dist(p, OBSTACLE) for p in asked) >= MIN_M - 1e-9  # no setpoint sent within min_m
    assert max(p[0] for p in asked) < OBSTACLE[0] - MIN_M + 1e-6
    rows = [list(map(float, r.split(","))) for r in (tmp_path / "run" / "flight.csv").read_text().splitlines()[1:]]
    flown = min(math.dist(r[4:7], OBSTACLE) for r in rows)
    assert flown >= MIN_M - 0.005, flown  # the vehicle followed its held setpoints (5 mm of tracking overshoot)
    assert rows[-1][1] == pytest.approx(0.0, abs=1e-6)  # the replay went on to its end once the way was clear
