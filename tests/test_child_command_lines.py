import pytest

"""Each child's command line and ready line is spelled in one place: hil.fly.children and firmware_model.wire.ready."""

import re
import sys
from pathlib import Path

from firmware_model.wire.ready import EMULATE_READY, GATEWAY_READY
from hil.fly.children import ChildCommand, bridge_argv, fly_children
from hil.fly.flight import FlyOptions

ROOT = Path(__file__).resolve().parent.parent
HIL = [sys.executable, "-m", "hil"]


def _argv(vehicle: str, **options) -> list[ChildCommand]:
    return fly_children(FlyOptions("S3-T3", vehicle, **options), "emu.json5" if options.get("mocap") else None)


@pytest.mark.unit
def test_fly_starts_the_px4_like_emulator_with_its_options():
    (child,) = _argv("emulated", controller="lee", speed=4.0, instance=3, profile="lab.toml",
                     signing_key="k.key", mocap="zenoh")
    assert (child.name, child.log_name, child.ready) == ("the emulated vehicle", "emulator.log", EMULATE_READY)
    assert child.argv == HIL + ["emulate", "--instance", "3", "--controller", "lee", "--speed", "4", "--mocap", "zenoh",
                          "--profile", "lab.toml", "--signing-key", "k.key", "--zenoh-config", "emu.json5",
                          "--lockstep"]


@pytest.mark.unit
def test_fly_starts_the_crtp_emulator_then_the_gateway_for_crazyflie_emulated():
    emu, gw = _argv("crazyflie:emulated", instance=2, signing_key="k.key")
    assert emu.argv == HIL + ["emulate", "--face", "crtp", "--instance", "2", "--controller", "pid", "--mocap",
                              "internal"]
    assert gw.argv == HIL + ["gateway", "--crazyflie", "udp://127.0.0.1:19852", "--instance", "2", "--mocap",
                             "internal", "--signing-key", "k.key"]
    assert (emu.ready, gw.ready, gw.log_name) == (EMULATE_READY, GATEWAY_READY, "gateway.log")


@pytest.mark.unit
def test_fly_starts_only_the_gateway_for_a_real_crazyflie():
    (gw,) = _argv("crazyflie:radio://0/80/2M/E7E7E7E7E7")
    assert gw.argv[len(HIL):len(HIL) + 3] == ["gateway", "--crazyflie", "radio://0/80/2M/E7E7E7E7E7"]


@pytest.mark.unit
def test_the_bridge_command_line_formats_seconds_and_omits_unset_options():
    assert bridge_argv(instance=1, speed=2.0, lost_after_s=0.25) == HIL + [
        "bridge", "--instance", "1", "--source", "zenoh", "--message", "odometry", "--speed", "2",
        "--lost-after", "0.25"]


def _sources() -> dict[Path, str]:
    dirs = ("hil", "firmware_model", "mocap_bridge", "bench", "tests")
    return {p: p.read_text(encoding="utf-8") for d in dirs for p in (ROOT / d).rglob("*.py")}


@pytest.mark.unit
def test_ready_lines_and_child_command_lines_have_one_owner():
    ready = re.compile(r"[\"'](emulate|bridge|gateway): ready")
    spelled = re.compile(r"[\"']-m[\"'], [\"']hil[\"'], [\"'](emulate|bridge|gateway)[\"']|"
                         r"hil_argv\([\"'](emulate|bridge|gateway)[\"']")
    for path, text in _sources().items():
        rel = path.relative_to(ROOT).as_posix()
        if rel != "firmware_model/wire/ready.py":
            assert not ready.search(text), f"{rel} spells a ready line: use firmware_model.wire.ready"
        # the CLI tests run `hil emulate|gateway ARGS` with raw, often wrong, options on purpose
        if rel != "hil/fly/children.py" and not re.fullmatch(r"tests/test_\w+_cli\.py", rel):
            assert not spelled.search(text), f"{rel} spells a child's command line: use hil.fly.children"
