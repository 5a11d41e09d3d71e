"""SESSION.toml of `hil fly --session` / `hil check --session`: what it accepts and what it refuses (exit 2)."""

from __future__ import annotations

import pytest

from hil.inputs.session_file import load_session
from trajectories.errors import InputError

pytestmark = pytest.mark.unit

PAIR = """\
[separation]
min_m = 0.2

[vehicles.left]
vehicle = "emulated"
trajectory = "S2-T4"
offset = [0.0, 0.15, 0.0]
controller = "mellinger"

[vehicles.right]
vehicle = "udpin:0.0.0.0:14541"
trajectory = "leg.csv"
offset = [0.0, -0.15, 0.0]
profile = "lab.toml"
mocap_body = "cf2"
instance = 7
"""


def test_a_pair_reads_with_files_relative_to_the_session_file(tmp_path):
    (tmp_path / "leg.csv").write_text("x")
    (tmp_path / "lab.toml").write_text("")
    path = tmp_path / "pair.toml"
    path.write_text(PAIR)
    s = load_session(str(path))
    assert s.min_separation_m == 0.2
    left, right = s.vehicles
    assert (left.name, left.vehicle, left.trajectory, left.offset, str(left.controller)) == \
        ("left", "emulated", "S2-T4", (0.0, 0.15, 0.0), "mellinger")
    assert right.trajectory == str(tmp_path / "leg.csv") and right.profile == str(tmp_path / "lab.toml")
    assert (right.mocap_body, right.instance, str(right.controller)) == ("cf2", 7, "pid")


@pytest.mark.parametrize("edit, named", [
    (("min_m = 0.2", "min_m = 0"), "[separation] min_m: must be within 0.01..10 m"),
    (("min_m = 0.2", "min = 0.2"), "[separation] min: unknown key"),
    (('offset = [0.0, 0.15, 0.0]', 'offset = [0.0, 0.15]'), "[vehicles.left] offset: must be [x, y, z]"),
    (('offset = [0.0, 0.15, 0.0]', 'offset = [0.0, "a", 0.0]'), "[vehicles.left] offset: must be a finite number"),
    (('vehicle = "emulated"', 'vehicle = "emulatd"'), "[vehicles.left] vehicle"),
    (('controller = "mellinger"', 'controller = "mpc"'), "[vehicles.left] controller: 'mpc'"),
    (('controller = "mellinger"', 'colour = "red"'), "[vehicles.left] colour: unknown key"),
    (('trajectory = "S2-T4"\n', ''), "[vehicles.left] trajectory: missing"),
    (("instance = 7", "instance = 40"), "[vehicles.right] instance: must be an integer within 0..39"),
    (('mocap_body = "cf2"', 'mocap_body = "a b"'), "[vehicles.right] mocap_body"),
    (("[vehicles.left]", "[vehicles.'le ft']"), "[vehicles.le ft]: a name is 1-32 of"),
    (("[separation]", "[separatoin]"), "[separatoin]: unknown table"),
    (("offset = [0.0, 0.15, 0.0]", "offset = [0.0, 0.15, 0.0"), "line 8: invalid TOML"),
])
def test_a_bad_session_file_is_one_error_naming_the_file_and_key(tmp_path, edit, named):
    path = tmp_path / "pair.toml"
    path.write_text(PAIR.replace(*edit))
    with pytest.raises(InputError) as exc:
        load_session(str(path))
    msg = str(exc.value)
    assert msg.startswith(f"{path}: ") and named in msg, msg
    assert "\n" not in msg


def test_a_session_needs_its_separation_and_at_least_one_vehicle(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[vehicles.a]\nvehicle = "emulated"\ntrajectory = "S2-T4"\n')
    with pytest.raises(InputError, match=r"\[separation\]: missing"):
        load_session(str(path))
    path.write_text("[separation]\nmin_m = 0.2\n[vehicles]\n")
    with pytest.raises(InputError, match=r"give 1\.\.10 vehicles"):
        load_session(str(path))


def test_the_example_pair_reads():
    from pathlib import Path

    s = load_session(str(Path(__file__).resolve().parents[1] / "examples" / "session_pair.toml"))
    assert [(v.name, v.offset[1]) for v in s.vehicles] == [("left", 0.15), ("right", -0.15)]
