"""The envelope check as a library (what `hil fly` calls before anything is armed)."""

import json

import numpy as np
import pytest

from safety.envelope import CheckReport, VehicleEnvelope, check
from safety.profile import DEFAULT_PROFILE
from trajectories import Trajectory, load_trajectory

CF = VehicleEnvelope(mass=0.029, max_thrust=0.48, max_tilt_deg=53.7, g=9.81, name="Crazyflie 2.x")


@pytest.mark.unit
def test_feasible_bundled_trial_passes_with_no_violation():
    report = check(load_trajectory("S2-T4"), DEFAULT_PROFILE, CF)
    assert isinstance(report, CheckReport)
    assert report.verdict == "pass" and report.exit_code == 0 and report.violations == ()
    assert report.figures["guard_clamped"] == 0 and report.figures["samples"] == 308
    assert [r.quantity for r in report.rows][:3] == ["fence containment", "feasible reference", "guard shaping (causal)"]
    assert "verdict: PASS" in report.format()
    json.dumps(report.as_dict())  # JSON-ready


@pytest.mark.unit
def test_trajectory_leaving_the_fence_is_refused_with_one_violation_per_excursion():
    t = np.arange(300) / 30.0
    z = 0.95 * np.sin(np.pi * t / 5.0) ** 2  # two slow humps to 1.95 m (inner ceiling 1.9), 0.6 m/s at most
    report = check(Trajectory(t, 0 * t, z, 30.0, "humps", "test"), DEFAULT_PROFILE, CF)
    assert report.verdict == "refused" and report.exit_code == 3
    assert [v.kind for v in report.violations] == ["fence", "fence"]
    worst = report.violations[0]
    assert worst.value == np.float64(1.0 + z[np.argmax(z[:150])]) and worst.limit == 1.9 and worst.unit == "m"
    assert worst.t == t[np.argmax(z[:150])]
    assert report.refusal_summary().startswith("humps: refused by the safety check: fence: z = 1.950 m")
    assert report.refusal_summary().endswith("(+1 more)")


@pytest.mark.sim
def test_a_weaker_vehicle_gets_warnings_and_a_feasible_plan_within_its_tilt():
    weak = VehicleEnvelope(mass=0.029, max_thrust=0.30, max_tilt_deg=5.0, name="weak")
    report = check(load_trajectory("S2-T4"), DEFAULT_PROFILE, weak)
    assert {w.kind for w in report.warnings} == {"tilt", "thrust"}
    assert all(w.t is not None and w.value > w.limit for w in report.warnings)
    # the plan stays within 5 deg of tilt, so it falls behind the kicks: further from the path than for a Crazyflie
    assert report.figures["shaping_max_m"] > 2 * check(load_trajectory("S2-T4"), DEFAULT_PROFILE, CF).figures["shaping_max_m"]
