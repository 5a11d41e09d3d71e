"""End to end over the whole Crazyflie path: `hil fly --vehicle crazyflie:emulated` (CRTP emulator + gateway)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from fly_support import Running, roomy_profile
from instances import held_instance

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

TRIAL = "S2-T4"


def _argv(out, *args: str) -> list[str]:
    return [sys.executable, "-m", "hil", "fly", TRIAL, "--out", str(out), *args]


def _fly(out, *args: str) -> dict:
    r = subprocess.run(_argv(out, *args), capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads((out / "metrics.json").read_text())


def test_crazyflie_emulated_tracks_within_10_percent_of_emulated(tmp_path):
    # the two flights fly side by side, each on an instance of its own, both in real time (cflib's link has no
    # notion of a sped-up vehicle): both see the same machine, so neither needs it to itself
    with held_instance() as n_emulated, held_instance() as n_cf:
        with Running(_argv(tmp_path / "emulated", "--vehicle", "emulated", "--instance", str(n_emulated))) as a, \
                Running(_argv(tmp_path / "crazyflie", "--vehicle", "crazyflie:emulated", "--instance", str(n_cf))) as b:
            flights = [run.finish(240) for run in (a, b)]
    for code, _, stderr in flights:
        assert code == 0, stderr[-2000:]
    base, cf = (json.loads((tmp_path / name / "metrics.json").read_text()) for name in ("emulated", "crazyflie"))
    assert cf["vehicle"] == "crazyflie:emulated"
    for axis in ("x", "z"):
        assert cf["mse"][axis] == pytest.approx(base["mse"][axis], rel=0.10), (axis, cf["mse"], base["mse"])
    assert (tmp_path / "crazyflie" / "gateway.log").read_text().count("crtp setpoints sent") == 1


def test_crazyflie_emulated_flies_on_external_pose_from_zenoh_mocap(instance, tmp_path):
    # the bridge is a process in the loop: beside another flight it once held the state back 0.23 s (real
    # time, load 4.5), past the default estimate timeout; the subject here is the path, not the failsafe
    m = _fly(tmp_path / "z", "--vehicle", "crazyflie:emulated", "--mocap", "zenoh", "--instance", str(instance),
             "--profile", roomy_profile(tmp_path))
    assert m["samples"] > 100 and m["mse"]["x"] is not None
