"""`hil fly --session`: several emulated vehicles in one session (issue 25 item 2), over real MAVLink on UDP.

Each vehicle is its own `hil emulate` (an instance held by the test); the trajectories are short ones the
test writes (2 s), flown at --speed 5.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
from pathlib import Path

import pytest
from fly_support import Running, assert_valid_run_dir, hil
from instances import held_instance

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

SPEED = "5"


def short_trajectory(directory: Path, name: str = "kick", seconds: float = 2.0, fps: int = 30) -> str:
    """Write a 2 s kick (5 cm in x, 3 cm in z) as trajectory CSV v1; return its path."""
    import math

    rows = [f"{k / fps:.6f},{0.05 * math.sin(math.pi * k / (seconds * fps)):.6f},"
            f"{0.03 * math.sin(2 * math.pi * k / (seconds * fps)):.6f}" for k in range(int(seconds * fps) + 1)]
    path = directory / f"{name}.csv"
    path.write_text(f"# kickflight-trajectory v1\n# id: {name}\n# fps: {fps}\n# source: test\nt,x,z\n"
                    + "\n".join(rows) + "\n")
    return str(path)


def session_file(directory: Path, instances: list[int], offsets: list[float], min_m: float = 0.2,
                 traj: str | None = None) -> Path:
    """Write a session of len(instances) emulated vehicles at lateral offsets ``offsets`` (m); return its path."""
    traj = traj or short_trajectory(directory)
    text = f"[separation]\nmin_m = {min_m}\n"
    for k, (inst, y) in enumerate(zip(instances, offsets, strict=True)):
        text += (f'\n[vehicles.v{k}]\nvehicle = "emulated"\ntrajectory = "{traj}"\noffset = [0.0, {y}, 0.0]\n'
                 f"instance = {inst}\n")
    path = directory / "session.toml"
    path.write_text(text)
    return path


@contextlib.contextmanager
def instances(n: int):
    """Hold ``n`` free emulator instances."""
    with contextlib.ExitStack() as stack:
        yield [stack.enter_context(held_instance()) for _ in range(n)]


def fly_session(path: Path, out: Path, timeout_s: float = 180.0) -> tuple[int, str, str]:
    with Running(hil("fly", "--session", str(path), "--speed", SPEED, "--out", str(out))) as run:
        return run.finish(timeout_s)


def test_two_vehicles_fly_a_mirrored_pair_30_cm_apart_from_one_start(tmp_path):
    out = tmp_path / "run"
    with instances(2) as ns:
        code, stdout, stderr = fly_session(session_file(tmp_path, ns, [0.15, -0.15]), out)
    assert code == 0, stderr[-3000:]
    doc = json.loads((out / "session.json").read_text())
    assert doc["result"] == "completed" and doc["stopped_by"] is None
    for name, y in (("v0", 0.15), ("v1", -0.15)):
        m = assert_valid_run_dir(out / name)
        assert m["fly"]["result"] == "completed" and m["samples"] > 50
        assert doc["vehicles"][name]["result"] == "completed"
        rows = (out / name / "flight.csv").read_text().splitlines()[1:]
        assert all(abs(float(r.split(",")[2]) - y) < 1e-9 for r in rows)  # ref_y: its leg's side
        ys = [float(r.split(",")[5]) for r in rows]
        assert abs(sum(ys) / len(ys) - y) < 0.02  # the vehicle flew there, not at the origin
    # no replay before both settled: both replays began at one host instant (within a frame at 5x)
    assert doc["start"]["replay_start_spread_ms"] < 1000.0 / 30 / 5 * 3
    assert doc["separation"]["min_seen_m"] >= 0.2
    assert "| v0 |" in (out / "summary.md").read_text()
    assert (out / "session.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert stderr.index("[v0] fly: replay (") > stderr.index("[v1] fly: settle")
    assert stderr.index("[v1] fly: replay (") > stderr.index("[v0] fly: settle")


def test_a_failsafe_on_one_vehicle_lands_both(tmp_path):
    out = tmp_path / "run"
    with instances(2) as ns:
        path = session_file(tmp_path, ns, [0.15, -0.15], traj=short_trajectory(tmp_path, seconds=6.0))
        with Running(hil("fly", "--session", str(path), "--speed", SPEED, "--out", str(out))) as run:
            pid = int(run.wait_line(r"\[v0\] fly: started the emulated vehicle \(instance \d+, pid (\d+)\)",
                                    120.0).group(1))
            run.wait_line(r"\[v0\] fly: replay ", 120.0)
            os.kill(pid, signal.SIGKILL)  # v0's vehicle is lost mid-replay
            code, stdout, stderr = run.finish(120.0)
    assert code == 1, stderr[-3000:]
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("error: session aborted: vehicle v0: the emulated vehicle was killed by SIGKILL"), last
    doc = json.loads((out / "session.json").read_text())
    assert doc["stopped_by"]["vehicle"] == "v0"
    other = json.loads((out / "v1" / "metrics.json").read_text())
    assert other["fly"]["result"] == "aborted" and other["fly"]["landed"] is True
    assert other["safety"]["failsafe"]["kind"] == "fleet"
    assert "vehicle v0 stopped" in other["safety"]["failsafe"]["cause"]
    assert re.search(r"\[v1\] fly: landed", stderr)


def test_ctrl_c_of_the_session_lands_every_vehicle(tmp_path):
    out = tmp_path / "run"
    with instances(2) as ns:
        path = session_file(tmp_path, ns, [0.15, -0.15], traj=short_trajectory(tmp_path, seconds=6.0))
        with Running(hil("fly", "--session", str(path), "--speed", SPEED, "--out", str(out))) as run:
            run.wait_line(r"\[v1\] fly: replay ", 120.0)
            run.proc.send_signal(signal.SIGINT)  # one Ctrl-C: every vehicle lands (not disarmed in the air)
            code, stdout, stderr = run.finish(120.0)
    assert code == 1, stderr[-3000:]
    for name in ("v0", "v1"):
        m = json.loads((out / name / "metrics.json").read_text())
        assert m["fly"]["result"] == "aborted" and m["fly"]["landed"] is True, m["fly"]
        assert m["fly"]["reason"] == "interrupted by SIGINT"
    assert "every vehicle that flew landed" in stderr.strip().splitlines()[-1]


def test_check_refuses_a_pair_that_would_collide_naming_pair_time_and_distance(tmp_path):
    path = session_file(tmp_path, [1, 2], [0.05, -0.05])
    with Running(hil("check", "--session", str(path))) as run:
        code, stdout, stderr = run.finish(120.0)
    assert code == 3, stderr
    lines = stderr.strip().splitlines()
    assert lines == ["error: vehicles v0 and v1: reference positions 0.100 m apart at t = 0.00 s, below "
                     "[separation] min_m = 0.2 m"]
    with Running(hil("fly", "--session", str(path), "--out", str(tmp_path / "run"))) as run:
        code, stdout, stderr = run.finish(120.0)
    assert code == 3 and "reference positions 0.100 m apart" in stderr
    assert not (tmp_path / "run").exists()  # refused before anything started


def test_four_vehicles_fly_one_session(tmp_path):
    out = tmp_path / "run"
    with instances(4) as ns:
        code, stdout, stderr = fly_session(session_file(tmp_path, ns, [-0.45, -0.15, 0.15, 0.45]), out, 240.0)
    assert code == 0, stderr[-3000:]
    doc = json.loads((out / "session.json").read_text())
    assert doc["result"] == "completed"
    for k in range(4):
        m = assert_valid_run_dir(out / f"v{k}")
        assert m["fly"]["result"] == "completed" and m["samples"] > 50
    assert doc["separation"]["min_seen_m"] >= 0.2  # rate and lateness per vehicle: python -m bench multi


def test_two_crazyflie_emulated_vehicles_fly_one_session_through_their_gateways(tmp_path):
    # each vehicle is the CRTP emulator behind its own `hil gateway` (real time: the gateway's rule)
    traj = short_trajectory(tmp_path)
    out = tmp_path / "run"
    with instances(2) as ns:
        text = "[separation]\nmin_m = 0.2\n" + "".join(
            f'\n[vehicles.cf{k}]\nvehicle = "crazyflie:emulated"\ntrajectory = "{traj}"\n'
            f"offset = [0.0, {y}, 0.0]\ninstance = {n}\n" for k, (n, y) in enumerate(zip(ns, (0.15, -0.15),
                                                                                           strict=True)))
        (tmp_path / "cf.toml").write_text(text)
        with Running(hil("fly", "--session", str(tmp_path / "cf.toml"), "--out", str(out))) as run:
            code, stdout, stderr = run.finish(240.0)
    assert code == 0, stderr[-3000:]
    doc = json.loads((out / "session.json").read_text())
    assert doc["result"] == "completed"
    for k in range(2):
        m = assert_valid_run_dir(out / f"cf{k}")
        assert m["fly"]["result"] == "completed" and m["vehicle"] == "crazyflie:emulated"
        assert (out / f"cf{k}" / "gateway.log").is_file()
    assert doc["separation"]["min_seen_m"] >= 0.2
