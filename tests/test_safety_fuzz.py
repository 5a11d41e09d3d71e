"""The guard is total and the CLI keeps its exit codes on adversarial input (issue 14, item 1).

Before: a 5e-324 s step gave NaN setpoints, steps below ~1e-162 s raised ZeroDivisionError,
positions above ~1e154 OverflowError ("internal error", exit 1). Hypothesis draws the
mixture (seed, share of NaN/inf/subnormal/huge values, of pathological time steps, value
scale, profile); numpy draws the streams (15,000 setpoints per example), so the suite offers
the guard 1.5e5 setpoints in a few seconds; `python -m bench fuzz` runs 10^6 (`--n N` more).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.cli import main
from safety.fuzz import FuzzCounts, run, stream
from safety.guard import Guard
from safety.profile import DEFAULT_PROFILE, profile_from_mapping
from trajectories.csvio import MAGIC

PER_EXAMPLE = 15_000
TOTAL = {"setpoints": 0}


@st.composite
def bounded_profiles(draw):
    """Profiles anywhere inside safety.profile.BOUNDS, down to the extremes."""
    lo = [draw(st.floats(-1000.0, 990.0)) for _ in range(3)]
    hi = [min(a + draw(st.floats(0.5, 2000.0)), 1000.0) for a in lo]
    margin = draw(st.floats(0.0, 0.2))
    origin = [(a + b) / 2 for a, b in zip(lo, hi)]
    return profile_from_mapping({
        "placement": {"origin": origin, "scale": draw(st.floats(1e-3, 100.0))},
        "fence": {"min": lo, "max": hi, "margin": margin},
        "limits": {"max_speed": draw(st.floats(1e-3, 50.0)), "max_accel": draw(st.floats(1e-2, 200.0))},
    }, source="hypothesis")


@pytest.mark.sim
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    p_special=st.sampled_from([0.0, 1e-3, 0.01, 0.1]),
    p_dt=st.sampled_from([0.0, 0.01, 0.1, 0.5]),
    scale=st.sampled_from([0.5, 5.0, 1e3, 1e154, 1e200, 1e300]),
    profile=st.one_of(st.just(DEFAULT_PROFILE), bounded_profiles()),
)
def test_guard_never_returns_nonfinite_nor_crashes_on_adversarial_streams(seed, p_special, p_dt, scale, profile):
    counts = run(profile, *stream(np.random.default_rng(seed), PER_EXAMPLE, p_special, p_dt, scale))
    TOTAL["setpoints"] += counts.setpoints
    assert counts.crashes == 0 and counts.nonfinite_outputs == 0 and counts.outside_fence == 0, counts
    assert counts.accepted + counts.refused == counts.setpoints


@pytest.mark.unit
@pytest.mark.parametrize("dt", [5e-324, 1e-320, 1e-170, 1e-15, 2e-15])
def test_guard_holds_on_a_subnormal_or_femtosecond_step(dt):
    guard = Guard(DEFAULT_PROFILE)
    guard.apply(0.0, (0.0, 0.0, 1.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0))
    sp = guard.apply(dt, (0.5, 0.0, 1.2), (0.2, 0.0, 0.0), (1.0, 0.0, 0.0))
    assert sp.pos == (0.0, 0.0, 1.0) and sp.vel == (0.0, 0.0, 0.0) and sp.clamped  # held, not NaN
    after = guard.apply(0.05, (0.01, 0.0, 1.0))
    assert all(math.isfinite(v) for v in after.pos) and after.pos[0] <= 0.05 * DEFAULT_PROFILE.limits.max_speed + 1e-12


@pytest.mark.unit
@pytest.mark.parametrize("value", [1e154, 1e200, -1e300, 1.7976931348623157e308])
def test_guard_clamps_huge_finite_values_without_overflow(value):
    guard = Guard(DEFAULT_PROFILE)
    guard.apply(0.0, (0.0, 0.0, 1.0))
    sp = guard.apply(0.1, (value, value, value), (value, -value, value), (value, value, -value))
    values = (*sp.pos, *sp.vel, *sp.acc, guard.stats.max_shift_m)
    assert all(math.isfinite(v) for v in values)
    assert math.hypot(*sp.vel) <= DEFAULT_PROFILE.limits.max_speed * (1 + 1e-12)
    assert guard.geofence.contains(sp.pos)


# -- the CLI: every exit 0, 2 or 3, one `error:` line, never a NaN in the table -------------------

_CELLS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True).map(repr),
    st.sampled_from(["5e-324", "1e-170", "1e154", "1e200", "1e309", "-1e308", "nan", "inf", "0", "1e-15"]),
)


@st.composite
def trajectory_texts(draw):
    n = draw(st.integers(2, 40))
    dt = draw(st.sampled_from([1 / 30, 5e-324, 1e-15, 1e-4, 1e-170, 1e3]))
    rows = []
    for k in range(n):
        t = repr(k * dt) if draw(st.integers(0, 9)) else draw(_CELLS)
        x = repr(0.01 * math.sin(k)) if draw(st.integers(0, 5)) else draw(_CELLS)
        z = repr(0.01 * math.cos(k)) if draw(st.integers(0, 5)) else draw(_CELLS)
        rows.append(f"{t},{x},{z}")
    return f"{MAGIC}\nt,x,z\n" + "\n".join(rows) + "\n"


@st.composite
def profile_texts(draw):
    big = st.sampled_from(["1e308", "-1e308", "1e300", "5e-324", "0.0", "1e-300", "2.0", "1.0", "nan", "inf"])
    table, key = draw(st.sampled_from([
        ("limits", "max_speed"), ("limits", "max_accel"), ("limits", "max_deviation"), ("placement", "scale"),
        ("fence", "margin"), ("failsafe", "mocap_timeout_s"), ("failsafe", "link_timeout_s"),
        ("vehicle", "mass"), ("vehicle", "max_thrust_per_motor"),
    ]))
    lines = [f"[{table}]", f"{key} = {draw(big)}"]
    if draw(st.booleans()):
        v = draw(big)
        lines += ["[fence]" if table != "fence" else "", f"min = [-{v}, -1.0, 0.2]".replace("--", ""), f"max = [{v}, 1.0, 2.0]"]
    return "\n".join(lines) + "\n"


@pytest.mark.sim
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(traj=trajectory_texts(), profile=st.one_of(st.none(), profile_texts()))
def test_check_exits_only_0_2_or_3_with_one_error_line(tmp_path, capsys, traj, profile):
    tp = tmp_path / "fuzz.csv"
    tp.write_text(traj)
    argv = ["check", str(tp)]
    if profile is not None:
        pp = tmp_path / "fuzz.toml"
        pp.write_text(profile)
        argv += ["--profile", str(pp)]
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc in (0, 2, 3), err
    assert "nan" not in out.lower() and "inf " not in out.lower()
    if rc:
        # one error line, last; before it only the warnings docs/CONTRACT.md lets `check` print (a mass
        # mismatch), which a refusal for hover (mass 2 kg) comes with
        *warnings, error = err.splitlines()
        assert error.startswith("error: ") and "internal error" not in error and err.endswith("\n"), err
        assert all(w.startswith("warning: ") for w in warnings), err


@pytest.mark.unit
@pytest.mark.parametrize("mass", ["5e-324", "1e-300", "0.0005"])
def test_check_refuses_a_vehicle_mass_below_a_gram_naming_the_field(tmp_path, capsys, mass):
    # Found by the test above in CI: mass 5e-324 kg passed "> 0", the check printed "t/w inf" and a
    # warning told the user to set ctrlMel.mass = 1e-300.
    tp = tmp_path / "t.csv"
    tp.write_text(f"{MAGIC}\nt,x,z\n" + "".join(f"{k / 30!r},{0.01 * math.sin(k)!r},0.0\n" for k in range(60)))
    pp = tmp_path / "p.toml"
    pp.write_text(f"[vehicle]\nmass = {mass}\n")
    assert main(["check", str(tp), "--profile", str(pp)]) == 2
    out, err = capsys.readouterr()
    assert err == f"error: {pp}: [vehicle].mass: must be at least 0.001 kg, got {float(mass)!r}\n"
    assert "inf" not in out


@pytest.mark.unit
def test_check_refuses_a_subnormal_time_step_naming_the_line(tmp_path, capsys):
    p = tmp_path / "sub.csv"
    p.write_text(f"{MAGIC}\nt,x,z\n0,0,0\n5e-324,0.001,0\n0.1,0.002,0\n")
    assert main(["check", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {p}:4: column t:") and "at least 0.0001 s apart" in err


@pytest.mark.unit
def test_check_refuses_femtosecond_steps_before_fly_could_take_off(tmp_path, capsys):
    p = tmp_path / "fs.csv"
    rows = "\n".join(f"{k * 1e-15:.17g},{0.001 * k},0" for k in range(50))
    p.write_text(f"{MAGIC}\nt,x,z\n{rows}\n")
    assert main(["check", str(p)]) == 2  # before: passed check, then fly aborted mid-replay
    assert ":4: column t:" in capsys.readouterr().err


@pytest.mark.unit
@pytest.mark.parametrize("where", ["x", "z"])
def test_check_refuses_a_position_beyond_a_kilometre(tmp_path, capsys, where):
    p = tmp_path / "far.csv"
    big = "1e200"
    p.write_text(f"{MAGIC}\nt,x,z\n0,0,0\n0.1,{big if where == 'x' else 0},{big if where == 'z' else 0}\n")
    assert main(["check", str(p)]) == 2
    assert f"column {where}: 1e+200 m is beyond" in capsys.readouterr().err


@pytest.mark.unit
def test_fuzz_counts_add_up():
    a = FuzzCounts(1, 1, 0, 0, 0, 0)
    assert (a + a).setpoints == 2
