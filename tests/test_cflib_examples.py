"""Bitcraze's own cflib examples, unmodified but the URI, against the emulated Crazyflie (issue 24, cflib).

The scripts are the ones in the sdist of the installed cflib (tools/cflib_examples.py puts them in
.venv/cflib-examples; `make test` runs it first). Each runs as a lab user runs it, `python
EXAMPLE.py` with ``CFLIB_URI`` pointing at the CRTP face (cflib's uri_helper reads it), in a
directory of its own (their TOC cache is ./cache), against an emulated Crazyflie in real time with the
default profile's fence, as `hil emulate --face crtp` runs it: one for the scripts that do not fly, a
fresh one (a power cycle) for each that flies. Before the names they use were
there: persistent_params stopped on ``ring.effect not in param TOC``, sbs_connect_log_param on
``stabilizer.estimator not in param TOC``, autonomous_sequence on ``Variable kalman.varPX not in
TOC`` (cflib's reset_estimator waits for the Kalman variances to settle).

The vehicle carries a Flow deck v2 (``[vehicle] decks = ["flow2"]``), which sbs_motion_commander waits
for (``deck.bcFlow2``); autonomous_sequence_high_level uploads its figure-8 into the trajectory memory
(before: IndexError, the emulator had no memories); sbs_swarm flies four emulated Crazyflies, its
four radio URIs replaced in a copy (the only change) since the script writes them in.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from crtp_support import crtp_server

from firmware_model.px4.geofence import FenceBox
from safety.profile import DEFAULT_PROFILE

pytestmark = [pytest.mark.integration, pytest.mark.slow]

EXAMPLES = Path(os.environ.get("KICKFLIGHT_CFLIB_EXAMPLES", Path(sys.prefix) / "cflib-examples"))
FENCE = FenceBox(DEFAULT_PROFILE.fence.min, DEFAULT_PROFILE.fence.max)


@pytest.fixture(scope="module")
def vehicle(module_instance):
    """One emulated Crazyflie (CRTP face, real time, pid, the default fence, a Flow deck v2) for the module."""
    if not (EXAMPLES / "VERSION").is_file():
        pytest.fail(f"cflib's examples are not in {EXAMPLES}: run `make test` (it calls tools/cflib_examples.py) "
                    "or set KICKFLIGHT_CFLIB_EXAMPLES")
    with crtp_server(module_instance, speed=1.0, fence=FENCE, decks=("flow2",)) as server:
        yield server, f"udp://127.0.0.1:{19850 + module_instance}"


@pytest.fixture
def fresh_vehicle(instance):
    """A Crazyflie just switched on, for each flying example: the firmware, and so the emulator, locks its
    supervisor when cflib's close_link ends a low-level flight (test_crtp_supervisor_console.py), so a
    lab power-cycles between these scripts."""
    with crtp_server(instance, speed=1.0, fence=FENCE, decks=("flow2",)) as server:
        yield server, f"udp://127.0.0.1:{19850 + instance}"


def run_example(rel: str, uri: str, cwd: Path, timeout_s: float) -> str:
    """Run examples/``rel`` unmodified with ``CFLIB_URI=uri``; return its output after asserting exit 0."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"CFLIB_URI": uri}
    p = subprocess.run([sys.executable, str(EXAMPLES / rel)], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=timeout_s)
    out = p.stdout + p.stderr
    assert p.returncode == 0, f"{rel} exited {p.returncode}:\n{out[-3000:]}"
    return out


def test_basiclog_logs_the_estimate_attitude_and_battery(vehicle, tmp_path):
    _, uri = vehicle
    out = run_example("logging/basiclog.py", uri, tmp_path, 60)
    lines = [ln for ln in out.splitlines() if "[Stabilizer]: stateEstimate.x:" in ln]
    assert len(lines) >= 20, out[-2000:]  # 100 ms period for 5 s
    assert all("pm.vbat: 4." in ln for ln in lines), lines[:3]


def test_basiclog_sync_logs_attitude(vehicle, tmp_path):
    _, uri = vehicle
    out = run_example("logging/basiclog_sync.py", uri, tmp_path, 60)
    assert sum("'stabilizer.roll'" in ln for ln in out.splitlines()) >= 5, out[-2000:]


def test_basicparam_writes_a_gain_the_vehicle_flies_with(vehicle, tmp_path):
    server, uri = vehicle
    params = server.vehicle.params
    out = run_example("parameters/basicparam.py", uri, tmp_path, 60)
    assert "Read back: pid_attitude.pitch_kd=0.1234" in out, out[-2000:]
    (kd,) = struct.unpack("<f", params.value_bytes(params.toc.ids["pid_attitude.pitch_kd"]))
    assert kd == pytest.approx(0.1234, abs=1e-6)  # the model's gain, not an echo


def test_persistent_params_stores_reads_and_clears_ring_effect(vehicle, tmp_path):
    server, uri = vehicle
    out = run_example("parameters/persistent_params.py", uri, tmp_path, 60)
    assert "ring.effect: PersistentParamState(is_stored=True, default_value=6, stored_value=10)" in out, out[-2000:]
    assert "ring.effect: PersistentParamState(is_stored=False, default_value=6, stored_value=None)" in out
    assert server.vehicle.ring_effect == 10 and not server.vehicle.params.stored


def test_sbs_connect_log_param_sets_the_kalman_estimator(vehicle, tmp_path):
    _, uri = vehicle
    out = run_example("step-by-step/sbs_connect_log_param.py", uri, tmp_path, 60)
    # its main sets the estimator to 2 and prints the value in force after each of three writes
    assert out.count("The crazyflie has parameter stabilizer.estimator set at number: 2") >= 1, out[-2000:]


def let_physics_finish(vehicles, seconds: float = 1.0) -> None:
    """Wait ``seconds`` of vehicle time after a script exits: the scripts stop the motors a few cm up
    (MotionCommander's land ends in a stop setpoint while pid still lags its descent), and the fall
    that follows takes about 0.15 s; a script that exits at once leaves the vehicle in the air."""
    ends = [v.t + seconds for v in vehicles]
    deadline = time.monotonic() + 10.0 * seconds
    while any(v.t < end for v, end in zip(vehicles, ends)) and time.monotonic() < deadline:
        time.sleep(0.02)


def fly_example(rel: str, server, uri: str, cwd: Path, timeout_s: float) -> tuple[str, list]:
    """Run a flying example; return its output and the vehicle's true positions every 50 ms meanwhile."""
    v = server.vehicle
    track: list[tuple[float, float, float]] = []
    done = threading.Event()

    def sample() -> None:
        while not done.is_set():
            track.append(v.sim.state().pos)
            time.sleep(0.05)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    try:
        out = run_example(rel, uri, cwd, timeout_s)
        let_physics_finish([v])
    finally:
        done.set()
        th.join(2)
    lo, hi = FENCE.lo, FENCE.hi
    assert all(lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1] and p[2] <= hi[2] for p in track)
    assert track[-1][2] < 0.03 and not v.sim.armed, track[-5:]  # landed, motors off
    return out, track


def test_autonomous_sequence_flies_its_square_and_lands(fresh_vehicle, tmp_path):
    """The example arms, waits for the Kalman variances, takes off, flies a 1 m square at 1.2 m and lands."""
    server, uri = fresh_vehicle
    out, track = fly_example("autonomy/autonomous_sequence.py", server, uri, tmp_path, 180)
    assert "Waiting for estimator to find position...success!" in out, out[-2000:]
    for corner in ((0.5, -0.5), (0.5, 0.5), (-0.5, 0.5), (-0.5, -0.5)):
        near = min(((p[0] - corner[0]) ** 2 + (p[1] - corner[1]) ** 2) ** 0.5 + abs(p[2] - 1.2) for p in track)
        assert near < 0.05, (corner, near)


def test_sbs_motion_commander_finds_the_flow_deck_takes_off_and_lands(fresh_vehicle, tmp_path):
    server, uri = fresh_vehicle
    out, track = fly_example("step-by-step/sbs_motion_commander.py", server, uri, tmp_path, 60)
    assert "Deck is attached!" in out, out[-2000:]
    z = [p[2] for p in track]
    # DEFAULT_HEIGHT 0.5 m for 3 s; MotionCommander climbs on a 0.2 m/s ramp of hover setpoints, which pid
    # overshoots by 4 cm (its z integrator winds up behind the ramp) and takes seconds to give back
    assert 0.48 < max(z) < 0.56 and sum(abs(zi - 0.5) < 0.05 for zi in z) > 40, z


def test_motion_commander_demo_flies_its_moves(fresh_vehicle, tmp_path):
    server, uri = fresh_vehicle
    out, track = fly_example("autonomy/motion_commander_demo.py", server, uri, tmp_path, 120)
    assert out.count("Doing other work") == 5
    # from 0.3 m (MotionCommander's default height): forward 0.8 m, up 0.5 m, and a half circle of 0.5 m
    # radius to the right that ends on the fence's y = -1 m face (fly_example checks it never left the box)
    assert max(p[0] for p in track) > 0.75 and 0.75 < max(p[2] for p in track) < 0.9
    assert min(p[1] for p in track) < -0.9


def test_autonomous_sequence_high_level_uploads_and_flies_the_figure8(fresh_vehicle, tmp_path):
    """Trajectory memory and the planner's Poly4D pieces: upload 10 pieces, define, start relative, land."""
    server, uri = fresh_vehicle
    out, track = fly_example("autonomy/autonomous_sequence_high_level.py", server, uri, tmp_path, 120)
    assert "The sequence is 7.3 seconds long" in out, out[-2000:]
    mem = server.vehicle.high_level.memory  # 10 pieces of struct poly4d (132 bytes), duration last
    durations = [struct.unpack_from("<f", mem, 132 * i + 128)[0] for i in range(10)]
    assert sum(durations) == pytest.approx(7.283185, abs=1e-5) and not any(mem[1320:])
    assert server.vehicle.supervisor.transitions[0][2] == "PreFlChecksPassed"
    # the figure-8 as the script's own coefficients draw it, from where the takeoff left the vehicle (0, 0, 1)
    ref = []
    for row in re.findall(r"^\s*\[([-0-9., ]+)\],", (EXAMPLES / "autonomy/autonomous_sequence_high_level.py")
                          .read_text(), re.M):
        c = [float(v) for v in row.split(",")]
        ref += [(sum(a * t ** k for k, a in enumerate(c[1:9])), sum(a * t ** k for k, a in enumerate(c[9:17])))
                for t in [c[0] * i / 50 for i in range(51)]]
    xs, ys = [p[0] for p in track], [p[1] for p in track]
    for got, want in ((min(xs), min(r[0] for r in ref)), (max(xs), max(r[0] for r in ref)),
                      (min(ys), min(r[1] for r in ref)), (max(ys), max(r[1] for r in ref))):
        assert abs(got - want) < 0.03, (got, want)  # mellinger flies the 2 m x 1 m figure within 3 cm of its extremes
    assert max(p[2] for p in track) < 1.1


def test_sbs_swarm_flies_four_crazyflies_in_parallel(tmp_path):
    """The swarm example with its four radio URIs replaced by four emulated Crazyflies (nothing else changed)."""
    from instances import held_instance

    src = (EXAMPLES / "step-by-step/sbs_swarm.py").read_text()
    radio = re.findall(r"'(radio://0/20/2M/E7E7E7E70[1-4])'", src)
    assert len(radio) == 4, radio
    with contextlib.ExitStack() as stack:
        ids = [stack.enter_context(held_instance()) for _ in range(4)]
        servers = [stack.enter_context(crtp_server(n, speed=1.0, fence=FENCE)) for n in ids]
        for old, n in zip(radio, ids):
            src = src.replace(f"'{old}'", f"'udp://127.0.0.1:{19850 + n}'")
        script = tmp_path / "sbs_swarm.py"
        script.write_text(src)
        tracks: list[list] = [[] for _ in servers]
        done = threading.Event()

        def sample() -> None:
            while not done.is_set():
                for tr, sv in zip(tracks, servers):
                    tr.append(sv.vehicle.sim.state().pos)
                time.sleep(0.05)

        th = threading.Thread(target=sample, daemon=True)
        th.start()
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        p = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                           timeout=180)
        let_physics_finish([sv.vehicle for sv in servers])
        done.set()
        th.join(2)
    out = p.stdout + p.stderr
    assert p.returncode == 0, out[-3000:]
    assert "Connected to  Crazyflies" in out and "Light check done" in out
    # each from (0, 0) up to 1 m, then its sequence of relative go_tos: the first corner, and where it lands
    for tr, sv, first, last in zip(tracks, servers, ((-0.5, 0.5), (0.5, 0.5), (0.5, -0.5), (-0.5, -0.5)),
                                   ((0.5, 0.0), (0.0, -0.5), (-0.5, 0.0), (0.0, 0.5))):
        near = min(math.dist(q, (*first, 1.0)) for q in tr)
        assert near < 0.05, (first, near)
        assert math.dist(tr[-1][:2], last) < 0.05 and tr[-1][2] < 0.03 and not sv.vehicle.sim.armed, tr[-1]
        assert sv.vehicle.params.writes >= 2 and sv.vehicle.led_bitmask == 0  # the light check: 255, then 0
