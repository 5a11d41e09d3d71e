"""`hil live` and `hil pose` refuse bad input with one line and exit 2 before anything starts."""

from __future__ import annotations

import socket

import pytest

from hil.cli import main
from hil.live.stream import POSE_BASE


@pytest.mark.parametrize("argv, words", [
    (["live", "--vehicle", "emulated", "--pose", "mocap/cf1/pose"], "--pose"),
    (["live", "--vehicle", "emulated", "--pose", "pose/a/b", "--rule", "reward", "--protocol", "p.toml"],
     "--rule: not with --protocol"),
    (["live", "--vehicle", "emulated", "--pose", "pose/a/b", "--pose-timeout", "0"], "--pose-timeout"),
    (["live", "--vehicle", "emulated", "--pose", "pose/a/b", "--protocol", "/nonexistent.toml"],
     "/nonexistent.toml"),
    (["pose", "replay", "S3-T3", "--drop", "1.5"], "--drop"),
    (["pose", "replay", "S3-T3", "--dropout", "3"], "--dropout"),
    (["pose", "replay", "NOPE"], "NOPE"),
    (["pose", "video", "/nonexistent.avi", "--marker", "aruco:7", "--marker-size", "0.04"], "/nonexistent.avi"),
])
@pytest.mark.unit
def test_bad_input_is_one_error_line_and_exit_2(argv, words, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and words in err[0]


@pytest.mark.unit
def test_an_origin_outside_the_fence_is_refused_before_anything_starts(tmp_path, capsys):
    lab = tmp_path / "lab.toml"
    lab.write_text("[placement]\norigin = [0.0, 0.0, 1.95]\n")
    assert main(["live", "--vehicle", "emulated", "--pose", "pose/a/b", "--profile", str(lab),
                 "--out", str(tmp_path / "run")]) == 2
    assert "origin" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


@pytest.mark.integration
def test_a_busy_pose_port_is_one_line_naming_the_instance(instance, capsys):
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", POSE_BASE + instance))
        s.listen()
        assert main(["pose", "replay", "S3-T3", "--instance", str(instance)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--instance {instance}" in err[0] and str(POSE_BASE + instance) in err[0]
