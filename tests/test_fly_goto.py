"""`hil fly --stream goto`: the trajectory as the Crazyflie's high-level goTos (issue 23, item 3).

A flight on the whole Crazyflie path (CRTP emulator + gateway, real time: the gateway refuses --speed) sends
a goTo every N frames instead of a low-level setpoint; options no vehicle can fly are usage errors.
"""

from __future__ import annotations

import json
import math
import subprocess

import pytest
from fly_support import ROOT, env, hil
from instances import held_instance

from firmware_model.wire.mavlink import TYPEMASK_GOTO_POSITION

SHORT = 2.0  # s of trajectory: the flight is about 40 s of take-off, settling, hold and landing around it


def _short_trajectory(path) -> None:
    rows = "\n".join(f"{k / 30:.6f},{0.03 * math.sin(2 * math.pi * k / 30):.6f},{0.02 * math.sin(math.pi * k / 30):.6f}"
                     for k in range(int(SHORT * 30)))
    path.write_text(f"# kickflight-trajectory v1\n# id: short\n# fps: 30\n# source: test\nt,x,z\n{rows}\n")


@pytest.mark.integration
@pytest.mark.parametrize(("args", "says"), [
    (("--vehicle", "emulated", "--stream", "goto"), "--stream goto: --vehicle emulated has no high-level commander"),
    (("--vehicle", "crazyflie:emulated", "--goto-every", "2"), "--goto-every: only with --stream goto"),
    (("--vehicle", "crazyflie:emulated", "--stream", "goto", "--goto-every", "0"), "--goto-every 0: must be within"),
    (("--vehicle", "crazyflie:emulated", "--stream", "goto", "--feedforward"), "--stream goto: not with --feedforward"),
    (("--vehicle", "crazyflie:emulated", "--stream", "waypoints"), "--stream"),
])
def test_a_goto_stream_no_vehicle_can_fly_is_one_usage_error(tmp_path, args, says):
    out = tmp_path / "run"
    proc = subprocess.run(hil("fly", "S3-T3", "--out", str(out), *args), cwd=ROOT, env=env(), capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and says in lines[0], lines
    assert not out.exists()  # nothing started


@pytest.mark.e2e
@pytest.mark.slow
def test_crazyflie_emulated_flies_a_goto_stream_to_completion(tmp_path):
    from pymavlink import mavutil

    traj = tmp_path / "short.csv"
    _short_trajectory(traj)
    out = tmp_path / "run"
    with held_instance() as n:
        proc = subprocess.run(hil("fly", str(traj), "--vehicle", "crazyflie:emulated", "--controller", "mellinger",
                                  "--stream", "goto", "--goto-every", "2", "--instance", str(n), "--out", str(out)),
                              cwd=ROOT, env=env(), capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "short mellinger (goto every 2, crazyflie:emulated): completed" in proc.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["fly"]["stream"] == "goto" and metrics["fly"]["goto_every"] == 2
    assert metrics["samples"] >= 55  # every frame recorded, not only those a goTo left at
    gotos = 30  # 60 frames, one goTo every 2
    assert metrics["fly"]["setpoints_sent"] == gotos
    assert f"high-level goTos {gotos}\n" in (out / "gateway.log").read_text()  # each one a CRTP go_to_2
    log = mavutil.mavlink_connection(str(out / "session.tlog"))
    durations = []
    while (m := log.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        if m.type_mask == TYPEMASK_GOTO_POSITION:
            durations.append(m.yaw_rate)
    assert len(durations) == gotos and all(d == pytest.approx(2 / 30, rel=1e-6) for d in durations)
    assert metrics["safety"]["breaches"] == 0 and metrics["safety"]["failsafe"] is None
    rows = [line.split(",") for line in (out / "flight.csv").read_text().splitlines()[1:]]
    xs = [float(r[4]) for r in rows]
    assert max(xs) - min(xs) > 0.03  # it flew the 6 cm kick (mellinger overshoots goTos: docs/command_path.md)
