"""`python -m bench --check` fails when a benchmark figure misses its target."""

import importlib
import types

import pytest

from bench import Target, target
from bench.__main__ import main, run

pytestmark = pytest.mark.unit


def _module(value: float):
    def bench_main(argv):
        target("fake figure [ms]", value, 1.0, higher_is_better=False)

    return types.SimpleNamespace(main=bench_main)


def test_check_exits_1_when_a_target_is_missed(capsys):
    assert run([("fake", _module(2.5))], [], check=True) == 1
    assert "fake figure [ms]: 2.5 (target <= 1): MISSED" in capsys.readouterr().out


def test_check_exits_0_when_every_target_is_met():
    assert run([("fake", _module(0.5)), ("other", _module(1.0))], [], check=True) == 0


def test_without_check_a_missed_target_only_prints():
    assert run([("fake", _module(9.0))], [], check=False) == 0


def test_nan_never_meets_a_target():
    assert not Target("x", float("nan"), 1.0, higher_is_better=True).met
    assert not Target("x", float("nan"), 1.0, higher_is_better=False).met


def test_an_unknown_benchmark_is_a_usage_error(capsys):
    assert main(["nosuchbench", "--check"]) == 2
    assert capsys.readouterr().err.startswith("error: unknown benchmark 'nosuchbench'")


def test_every_benchmark_imports_and_has_a_main():
    # a name renamed elsewhere (bench_soak imported a ready-line constant that had moved) breaks only the
    # benchmark, which no other test runs
    from bench.__main__ import discover

    for short, module in discover().items():
        assert callable(importlib.import_module(module).main), short
