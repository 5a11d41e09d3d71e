"""Configuration choices: one registry each, validated once, the CLI derived from them, duplicate gains refused."""

import types

import pytest

from firmware_model.crazyflie.controllers import CONTROLLERS, _registry, lee, mellinger, pid
from firmware_model.crazyflie.gains import Gain
from firmware_model.options import Controller, MocapMode
from hil.cli import build_parser
from hil.replay.plan import RunMode
from safety.profile import ACTIONS, FailsafeAction
from trajectories.errors import InputError, parse_choice, values

pytestmark = pytest.mark.unit


def _choices(command: str, option: str) -> tuple[str, ...]:
    sub = next(a for a in build_parser()._actions if a.dest == "command").choices[command]
    return tuple(next(a for a in sub._actions if option in a.option_strings).choices)


def test_the_controller_registry_is_the_enum():
    assert tuple(CONTROLLERS) == values(Controller) == ("pid", "mellinger", "lee")


@pytest.mark.parametrize("command", ["simulate", "fly", "emulate"])
def test_cli_controller_choices_come_from_the_registry(command):
    assert _choices(command, "--controller") == values(Controller)


@pytest.mark.parametrize("command", ["fly", "emulate"])
def test_cli_mocap_choices_come_from_the_enum(command):
    assert _choices(command, "--mocap") == values(MocapMode)


@pytest.mark.parametrize("kind", [Controller, MocapMode, RunMode, FailsafeAction])
def test_every_choice_parses_to_its_member_and_a_typo_is_refused_naming_the_option(kind):
    for member in kind:
        assert parse_choice(kind, member.value, "--x") is member
        assert f"{member}" == member.value  # formats as its value in file names and messages
    with pytest.raises(InputError, match=r"^--x: unknown .* 'nonsense' \(have: "):
        parse_choice(kind, "nonsense", "--x")


def test_profile_actions_are_the_failsafe_enum():
    assert ACTIONS == ("land", "hold")


def test_a_gain_name_shared_by_two_controllers_is_refused():
    clash = types.SimpleNamespace(**{k: getattr(lee, k) for k in ("NAME", "USES_FEEDFORWARD", "FIRMWARE", "STATE_SIZE",
                                                                  "control", "reset", "run_ticks", "run_track")})
    clash.GAINS = lee.GAINS[:-1] + (Gain(pid.GAINS[0].name, 1.0, "1", "test"),)
    with pytest.raises(ValueError, match=f"gain name '{pid.GAINS[0].name}' of lee is already pid's"):
        _registry((pid, mellinger, clash))


def test_modules_that_disagree_with_the_enum_are_refused():
    with pytest.raises(ValueError, match="do not match"):
        _registry((pid, lee))
