"""`hil check`: verdicts and exit codes on trajectories built just inside and just outside each limit.

Every case writes a real trajectory CSV (and profile TOML) into tmp_path and
runs `hil.cli.main`, as a user would.
"""

import json

import numpy as np
import pytest

from hil.cli import main

FPS = 30.0


def write_traj(tmp_path, name, t, x, z, fps=FPS):
    """Write a kickflight-trajectory v1 CSV (our own minimal writer, independent of trajectories.csvio)."""
    lines = ["# kickflight-trajectory v1", f"# id: {name}", f"# fps: {fps:g}", "# source: test", "t,x,z"]
    lines += [f"{a:.6f},{b:.6f},{c:.6f}" for a, b, c in zip(t, x, z)]
    path = tmp_path / f"{name}.csv"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def write_profile(tmp_path, text, name="lab.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def hump(peak, duration=8.0):
    """Return t, d: a raised-cosine excursion 0 -> peak -> 0 (m) over ``duration`` s: slow, smooth."""
    t = np.arange(int(duration * FPS) + 1) / FPS
    return t, peak * (1.0 - np.cos(2.0 * np.pi * t / duration)) / 2.0


def speed_bump(v_peak, hold_s=0.4, ramp_s=0.5):
    """Return t, d: a path whose speed rises smoothly to ``v_peak`` (m/s), holds, and falls back to rest."""
    n_ramp = int(ramp_s * FPS)
    ramp = v_peak * (1.0 - np.cos(np.pi * np.arange(n_ramp) / n_ramp)) / 2.0
    v = np.concatenate([np.zeros(15), ramp, np.full(int(hold_s * FPS), v_peak), ramp[::-1], np.zeros(30)])
    d = np.concatenate([[0.0], np.cumsum(v[:-1]) / FPS])
    return np.arange(d.size) / FPS, d


def run(capsys, *argv):
    rc = main(["check", *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


# -- fence ------------------------------------------------------------------------------------------


@pytest.mark.unit
def test_trajectory_just_inside_the_fence_minus_margin_passes(tmp_path, capsys):
    t, d = hump(0.895)  # origin z 1.0 -> 1.895 m, inner ceiling 1.9 m
    rc, out, err = run(capsys, write_traj(tmp_path, "up_in", t, 0 * t, d))
    assert rc == 0 and err == ""
    assert "fence containment         +0.005 m" in out and "verdict: PASS" in out


@pytest.mark.unit
def test_trajectory_just_outside_the_fence_minus_margin_is_refused_with_time_value_limit(tmp_path, capsys):
    t, d = hump(0.905)
    rc, out, err = run(capsys, write_traj(tmp_path, "up_out", t, 0 * t, d))
    assert rc == 3
    assert "violation: fence: z = 1.905 m at t=4.00 s is beyond 1.900 m (fence max 2 m, margin 0.1 m)" in out
    assert "shaping:" not in out  # a slow path needs no shaping: only the fence is at fault
    assert "verdict: REFUSED (1 violation(s)" in out
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: up_out: refused by the safety check: fence: z = 1.905 m")


@pytest.mark.unit
def test_smaller_margin_lets_the_same_trajectory_pass(tmp_path, capsys):
    t, d = hump(0.905)
    lab = write_profile(tmp_path, "[fence]\nmargin = 0.09\n")
    rc, out, _ = run(capsys, write_traj(tmp_path, "up_out", t, 0 * t, d), "--profile", lab)
    assert rc == 0 and "+0.005 m" in out


@pytest.mark.unit
@pytest.mark.parametrize("peak,rc", [(-0.895, 0), (-0.905, 3)])
def test_fence_on_the_x_axis(tmp_path, capsys, peak, rc):
    t, d = hump(peak)
    got, out, _ = run(capsys, write_traj(tmp_path, "side", t, d, 0 * t))
    assert got == rc
    if rc == 3:
        assert "fence: x = -0.905 m at t=4.00 s is beyond -0.900 m (fence min -1 m, margin 0.1 m)" in out


@pytest.mark.unit
def test_scale_can_push_a_small_trajectory_out_of_the_fence(tmp_path, capsys):
    t, d = hump(0.1)
    path = write_traj(tmp_path, "small", t, 0 * t, d)
    assert run(capsys, path)[0] == 0
    lab = write_profile(tmp_path, "[placement]\nscale = 9.5\n")  # 0.95 m up: beyond 1.9
    rc, out, _ = run(capsys, path, "--profile", lab)
    assert rc == 3 and "z = 1.950 m" in out


# -- speed and shaping ------------------------------------------------------------------------------

BIG_FENCE = "[fence]\nmin = [-3.0, -1.0, 0.2]\nmax = [3.0, 1.0, 2.0]\n"


@pytest.mark.unit
def test_speed_just_below_max_speed_is_not_shaped(tmp_path, capsys):
    t, d = speed_bump(0.98)
    rc, out, _ = run(capsys, write_traj(tmp_path, "v098", t, d, 0 * t), "--profile", write_profile(tmp_path, BIG_FENCE))
    assert rc == 0
    assert "guard shaping (causal)" in out and "0.0000 m max (0 of" in out


@pytest.mark.unit
def test_speed_above_max_speed_is_shaped_and_refused_beyond_max_deviation(tmp_path, capsys):
    t, d = speed_bump(1.3)
    path = write_traj(tmp_path, "v130", t, d, 0 * t)
    # the guard holds 1 m/s while the target runs faster: its lag is the integral of the excess speed;
    # the feasible reference, planned over the whole path, starts early and ends late: half of it each way
    v = np.diff(d) * FPS
    lag = float(np.sum(np.clip(v - 1.0, 0.0, None)) / FPS) / 2
    rc, out, _ = run(capsys, path, "--json", "--profile", write_profile(tmp_path, BIG_FENCE))
    report = json.loads(out)
    shift = report["figures"]["shaping_max_m"]
    assert shift == pytest.approx(lag, rel=0.1)
    assert rc == 3 and report["verdict"] == "refused" and report["exit_code"] == 3
    v0 = report["violations"][0]
    assert v0["kind"] == "shaping" and v0["limit"] == 0.02 and v0["unit"] == "m"
    guard = report["figures"]["guard_shaping_max_m"]  # position mode flies the guard's lag: twice the feasible's
    assert guard == pytest.approx(2 * lag, rel=0.1)
    assert max(v["value"] for v in report["violations"]) == pytest.approx(guard)
    assert 0.5 < v0["t"] < 2.0
    assert any(w["kind"] == "speed" for w in report["warnings"])

    # the verdict flips exactly at max_deviation, for the shaping of either mode (issue 21: before, the guard's
    # position-mode shaping, what `fly` flies by default, was only "shaped" and passed)
    just_above = write_profile(tmp_path, BIG_FENCE + f"[limits]\nmax_deviation = {guard * 1.01:.6f}\n", "above.toml")
    between = write_profile(tmp_path, BIG_FENCE + f"[limits]\nmax_deviation = {shift * 1.01:.6f}\n", "between.toml")
    just_below = write_profile(tmp_path, BIG_FENCE + f"[limits]\nmax_deviation = {shift * 0.99:.6f}\n", "below.toml")
    rc, out, _ = run(capsys, path, "--profile", just_above)
    assert rc == 0 and "warning: speed: the trajectory reaches 1.3" in out
    rc, out, err = run(capsys, path, "--profile", between)
    assert rc == 3 and "violation: shaping: the guard's causal shaping (position mode" in out
    assert "violation: shaping: the feasible reference" not in out
    rc, out, err = run(capsys, path, "--profile", just_below)
    assert rc == 3 and "violation: shaping: the feasible reference (speed 1 m/s" in out and "refused by the safety check: shaping" in err


@pytest.mark.unit
def test_higher_speed_limit_lets_the_fast_trajectory_pass_unchanged(tmp_path, capsys):
    t, d = speed_bump(1.3)
    lab = write_profile(tmp_path, BIG_FENCE + "[limits]\nmax_speed = 1.35\n")
    rc, out, _ = run(capsys, write_traj(tmp_path, "v130", t, d, 0 * t), "--profile", lab)
    assert rc == 0 and "0.0000 m max (0 of" in out


@pytest.mark.unit
def test_acceleration_beyond_the_limit_is_shaped_and_refused_when_it_moves_setpoints_too_far(tmp_path, capsys):
    t = np.arange(240) / FPS
    d = 0.05 * np.sin(2 * np.pi * 3.0 * t)  # 3 Hz, 5 cm: 17.8 m/s^2 against 8 (0.94 m/s: within max_speed)
    path = write_traj(tmp_path, "shake", t, d, 0 * t)
    rc, out, _ = run(capsys, path)
    assert rc == 3 and "violation: shaping" in out and "peak accel (smoothed)" in out
    gentle = write_traj(tmp_path, "gentle", t, 0.02 * np.sin(2 * np.pi * 2.0 * t), 0 * t)  # 3.2 m/s^2
    rc, out, _ = run(capsys, gentle)
    assert rc == 0


# -- the vehicle: warnings, not refusals ------------------------------------------------------------


@pytest.mark.unit
def test_demands_beyond_the_vehicle_are_warnings_with_the_tracking_consequence(tmp_path, capsys):
    t = np.arange(240) / FPS
    z = 0.07 * np.sin(2 * np.pi * 3.0 * t)  # 24.9 m/s^2 peak: thrust T/W ~3.5 up, faster than g down
    lab = write_profile(tmp_path, "[limits]\nmax_speed = 3.0\nmax_accel = 60.0\n")
    rc, out, err = run(capsys, write_traj(tmp_path, "kick", t, 0 * t, z), "--profile", lab, "--json")
    report = json.loads(out)
    # the feasible reference keeps the vehicle's thrust and never asks for more than it can fall: refused
    assert rc == 3 and report["verdict"] == "refused" and {v["kind"] for v in report["violations"]} == {"shaping"}
    kinds = {w["kind"]: w for w in report["warnings"]}
    assert {"thrust", "freefall"} <= set(kinds)
    # the battery's ceiling (4 x 0.191 N at 3.7 V, motors after compensation), not 4 x THRUST_MAX
    assert kinds["thrust"]["limit"] == pytest.approx(0.764, abs=1e-3) and kinds["thrust"]["value"] > 0.764
    assert "undershoot" in kinds["thrust"]["message"]


@pytest.mark.unit
def test_vehicle_override_changes_the_envelope(tmp_path, capsys):
    t = np.arange(240) / FPS
    z = 0.05 * np.sin(2 * np.pi * 1.5 * t)  # 4.4 m/s^2: T/W 1.45 needed
    path = write_traj(tmp_path, "kick", t, 0 * t, z)
    rc, out, _ = run(capsys, path, "--json")
    assert rc == 0 and not [w for w in json.loads(out)["warnings"] if w["kind"] == "thrust"]
    heavy = write_profile(tmp_path, "[vehicle]\nmass = 0.060\n")  # T/W 1.3 only
    rc, out, _ = run(capsys, path, "--json", "--profile", heavy)
    # the feasible reference of the heavier vehicle cannot climb as fast: refused, with the thrust warning
    assert rc == 3 and [w for w in json.loads(out)["warnings"] if w["kind"] == "thrust"]


# -- frame rate and duration ------------------------------------------------------------------------


@pytest.mark.unit
def test_short_trajectory_and_odd_frame_rate_are_warnings(tmp_path, capsys):
    t = np.arange(15) / FPS
    rc, out, _ = run(capsys, write_traj(tmp_path, "short", t, 0 * t, 0 * t, fps=500))
    assert rc == 0
    assert "warning: duration: 0.47 s is shorter than 1 s" in out
    assert "warning: fps: 500 fps is outside 1..240" in out


@pytest.mark.unit
def test_samples_not_matching_the_fps_header_are_a_warning(tmp_path, capsys):
    t = np.arange(60) / 60.0
    rc, out, _ = run(capsys, write_traj(tmp_path, "rate", t, 0 * t, 0 * t, fps=30))
    assert rc == 0 and "the header says 30 fps but samples come at 60.00 Hz" in out


# -- malformed input --------------------------------------------------------------------------------


@pytest.mark.unit
def test_malformed_trajectory_file_is_exit_2_with_one_error_line(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    path.write_text("# kickflight-trajectory v1\n# fps: 30\nt,x,z\n0.0,0.0,0.0\n0.0,0.1,nan\n")
    rc, out, err = run(capsys, str(path))
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "bad.csv" in lines[0]


@pytest.mark.unit
def test_unknown_trajectory_is_exit_2(tmp_path, capsys):
    rc, _, err = run(capsys, str(tmp_path / "missing.csv"))
    assert rc == 2 and err.startswith("error: ") and "missing.csv" in err


# -- the bundled trials under the default profile ---------------------------------------------------

BUNDLED = {
    "S1-T1": 0, "S2-T1": 0, "S2-T4": 0, "S2-T5": 0, "S3-T3": 0, "S4-T1": 0, "S5-T2": 3,
    "S6-T1": 0, "S7-T2": 0, "S8-T1": 0, "S9-T1": 0, "S9-T2": 0, "S10-T1": 0,
}


@pytest.mark.unit
def test_every_bundled_trial_is_covered():
    from trajectories.dataset import bundled_ids

    assert sorted(BUNDLED) == sorted(bundled_ids())


@pytest.mark.sim
@pytest.mark.parametrize("trial", sorted(BUNDLED))
def test_bundled_trial_verdict_under_the_default_profile(capsys, trial):
    rc, out, err = run(capsys, trial, "--json")
    report = json.loads(out)
    assert rc == BUNDLED[trial] == report["exit_code"]
    assert report["figures"]["fence_min_margin_m"] > 0.5  # cm-scale kicks stay far inside the fence
    if rc == 3:
        assert all(v["kind"] == "shaping" for v in report["violations"])
        assert err.startswith(f"error: {trial}: refused by the safety check: shaping")
    else:
        assert report["figures"]["shaping_max_m"] <= 0.02


# -- hover ------------------------------------------------------------------------------------------


@pytest.mark.sim
def test_a_vehicle_too_heavy_to_hover_is_refused_with_exit_3(tmp_path, capsys):
    t, d = hump(0.05)
    traj = write_traj(tmp_path, "gentle", t, d, 0 * t)
    rc, out, _ = run(capsys, traj, "--profile", write_profile(tmp_path, "[vehicle]\nmass = 0.027\n", "light.toml"))
    assert rc == 0 and "verdict: PASS" in out
    rc, out, err = run(capsys, traj, "--profile", write_profile(tmp_path, "[vehicle]\nmass = 0.09\n", "heavy.toml"))
    assert rc == 3, out + err
    assert "hover:" in out + err and "verdict: REFUSE" in out
