"""The lab profile: CONTRACT.md defaults, and every impossible or misspelt profile refused with exit 2."""

import math

import pytest

from hil.cli import main
from safety.profile import DEFAULT_PROFILE, load_profile
from trajectories.errors import InputError

pytestmark = pytest.mark.unit

FULL = """
[placement]
origin = [0.1, -0.2, 1.2]
scale = 2
[fence]
min = [-1.5, -1.0, 0.3]
max = [1.5, 1.0, 2.5]
margin = 0.2
[limits]
max_speed = 1.5
max_accel = 10.0
max_deviation = 0.03
[failsafe]
action = "hold"
mocap_timeout_s = 0.3
link_timeout_s = 2.0
[vehicle]
mass = 0.031
"""


def write(tmp_path, text, name="lab.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_defaults_are_the_contract_values():
    p = load_profile(None)
    assert p is DEFAULT_PROFILE and p.source == "defaults"
    assert p.placement.origin == (0.0, 0.0, 1.0) and p.placement.scale == 1.0
    assert p.fence.min == (-1.0, -1.0, 0.2) and p.fence.max == (1.0, 1.0, 2.0) and p.fence.margin == 0.1
    assert (p.limits.max_speed, p.limits.max_accel, p.limits.max_deviation) == (1.0, 8.0, 0.02)
    assert (p.failsafe.action, p.failsafe.mocap_timeout_s, p.failsafe.link_timeout_s) == ("land", 0.2, 1.0)
    assert dict(p.vehicle) == {}
    assert p.fence.inner_min == pytest.approx((-0.9, -0.9, 0.3)) and p.fence.inner_max == pytest.approx((0.9, 0.9, 1.9))


def test_full_profile_is_read_into_typed_values(tmp_path):
    p = load_profile(write(tmp_path, FULL))
    assert p.placement.origin == (0.1, -0.2, 1.2) and isinstance(p.placement.scale, float) and p.placement.scale == 2.0
    assert p.fence.max == (1.5, 1.0, 2.5) and p.fence.margin == 0.2
    assert p.limits.max_deviation == 0.03
    assert p.failsafe.action == "hold" and p.failsafe.link_timeout_s == 2.0
    assert dict(p.vehicle) == {"mass": 0.031}
    assert p.source.endswith("lab.toml")
    with pytest.raises(TypeError):
        p.vehicle["mass"] = 1.0  # read-only mapping


def test_missing_keys_take_the_defaults(tmp_path):
    p = load_profile(write(tmp_path, "[limits]\nmax_speed = 0.5\n"))
    assert p.limits.max_speed == 0.5 and p.limits.max_accel == 8.0
    assert p.fence == DEFAULT_PROFILE.fence and p.placement == DEFAULT_PROFILE.placement


BAD = [
    ("[fence]\nmragin = 0.1\n", "[fence] mragin: unknown key"),
    ("[fences]\nmargin = 0.1\n", "[fences]: unknown table"),
    ("speed = 1\n", "speed: unknown key outside any table"),
    ("limits = 1\n", "limits: must be a table [limits]"),
    ("[fence]\nmin = [1.0, -1.0, 0.2]\nmax = [1.0, 1.0, 2.0]\n", "[fence] min: x = 1 must be below max x = 1"),
    ("[fence]\nmin = [-1.0, 3.0, 0.2]\n", "[fence] min: y = 3 must be below max"),
    ("[fence]\nmargin = -0.1\n", "[fence] margin: must be within 0..10"),
    ("[fence]\nmargin = 0.9\n", "[fence] margin: 0.9 m leaves no room along z"),
    ("[fence]\nmin = [-1, -1]\n", "[fence] min: must be a list of 3 numbers"),
    ("[fence]\nmax = [1.0, 1.0, \"2\"]\n", "[fence] max[2]: must be a number, not string"),
    ("[fence]\nmargin = nan\n", "[fence] margin: must be finite"),
    ("[placement]\nscale = 0\n", "[placement] scale: must be within 0.001..100"),
    ("[placement]\nscale = -2.0\n", "[placement] scale: must be within"),
    ("[placement]\nscale = true\n", "[placement] scale: must be a number, not boolean"),
    ("[placement]\norigin = [0.0, 0.0, 1.95]\n", "[placement] origin: z = 1.95 is outside the fence minus the margin"),
    ("[placement]\norigin = [-0.95, 0.0, 1.0]\n", "[placement] origin: x = -0.95 is outside"),
    ("[limits]\nmax_speed = -1\n", "[limits] max_speed: must be within 0.001..50"),
    ("[limits]\nmax_accel = 0\n", "[limits] max_accel: must be within"),
    ("[limits]\nmax_deviation = -0.01\n", "[limits] max_deviation: must be within 0..10"),
    ("[limits]\nmax_speed = inf\n", "[limits] max_speed: must be finite"),
    ("[failsafe]\naction = \"drift\"\n", "[failsafe] action: must be one of 'land', 'hold'"),
    ("[failsafe]\nmocap_timeout_s = 0\n", "[failsafe] mocap_timeout_s: must be within"),
    ("[failsafe]\nlink_timeout_s = -1\n", "[failsafe] link_timeout_s: must be within"),
    # beyond the physical bounds (issue 14: these were accepted, then overflowed the guard)
    ("[limits]\nmax_speed = 1e308\n", "[limits] max_speed: must be within 0.001..50, not 1e+308"),
    ("[placement]\nscale = 1e300\n", "[placement] scale: must be within 0.001..100"),
    ("[fence]\nmin = [-1e308, -1.0, 0.2]\n", "[fence] min: x = -1e+308 is beyond the +-1000 m a lab may span"),
    ("[fence]\nmax = [1.0, 1e308, 2.0]\n", "[fence] max: y = 1e+308 is beyond"),
    ("[failsafe]\nmocap_timeout_s = 1e-300\n", "[failsafe] mocap_timeout_s: must be within 0.001..60"),
    ("[vehicle]\nmass = \"heavy\"\n", "[vehicle] mass: must be a number"),
    ("[fence]\nmargin = 0.1\nmargin = 0.2\n", "line 3: invalid TOML"),
    ("[limits\nmax_speed = 1\n", "line 1: invalid TOML"),
]


@pytest.mark.parametrize("text,expected", BAD, ids=[e for _, e in BAD])
def test_bad_profile_is_refused_naming_file_and_key(tmp_path, text, expected):
    path = write(tmp_path, text)
    with pytest.raises(InputError) as info:
        load_profile(path)
    msg = str(info.value)
    assert msg.startswith(path + ": ")
    assert expected in msg
    assert "\n" not in msg


CLI_BAD = [b for b in BAD if b[1].split(":")[0] in ("[fence] mragin", "[fence] min", "[placement] origin", "[failsafe] action", "line 1")]


@pytest.mark.parametrize("text,expected", CLI_BAD, ids=[e for _, e in CLI_BAD])
def test_hil_check_with_bad_profile_exits_2_with_one_error_line(tmp_path, capsys, text, expected):
    path = write(tmp_path, text)
    rc = main(["check", "S2-T4", "--profile", path])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("error: ") and expected in err[0]


def test_missing_profile_file_is_exit_2(tmp_path, capsys):
    rc = main(["check", "S2-T4", "--profile", str(tmp_path / "nope.toml")])
    err = capsys.readouterr().err
    assert rc == 2 and "nope.toml: cannot read lab profile" in err


def test_unknown_vehicle_parameter_is_refused_by_firmware_model_with_exit_2(tmp_path, capsys):
    path = write(tmp_path, "[vehicle]\nmas = 0.03\n")
    rc = main(["check", "S2-T4", "--profile", path])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "[vehicle].mas" in err[0] and path in err[0]


def test_inner_box_is_fence_minus_margin_on_every_face(tmp_path):
    p = load_profile(write(tmp_path, FULL))
    assert all(math.isclose(a, b + 0.2) for a, b in zip(p.fence.inner_min, p.fence.min))
    assert all(math.isclose(a, b - 0.2) for a, b in zip(p.fence.inner_max, p.fence.max))


@pytest.mark.parametrize("key, value", [("mass", "1e300"), ("arm_length", "1e200"), ("k_f", "1e30"), ("ground_z", "-1e308")])
def test_vehicle_overrides_beyond_physical_bounds_are_refused_by_check(tmp_path, capsys, key, value):
    # issue 14: [vehicle] numbers were finite-checked only; mass = 1e300 overflowed the dynamics
    from hil.cli import main

    path = write(tmp_path, f"[vehicle]\n{key} = {value}\n")
    assert main(["check", "S2-T4", "--profile", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"[vehicle].{key}: must be at most" in err and err.count("\n") == 1
