"""The suite's own rules (tests/conftest.py): one cost tier per test, held at run time; no MAVSDK left to the GC."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest_plugins = ("pytester",)
pytestmark = pytest.mark.unit

CONFTEST = (Path(__file__).parent / "conftest.py").read_text()
MARKERS = "[pytest]\nmarkers =\n    unit: u\n    sim: s\n    integration: i\n    e2e: e\n    solo: o\n    bridge: b\n"


@pytest.fixture
def suite(pytester):
    """A pytester directory with this suite's conftest and markers."""
    pytester.makeconftest(CONFTEST)
    pytester.makeini(MARKERS)
    return pytester


def test_a_test_without_a_tier_is_refused_at_collection(suite):
    suite.makepyfile(test_x="def test_nothing():\n    pass\n")
    result = suite.runpytest_inprocess("-p", "no:cacheprovider")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*exactly one of the tiers*", "*test_x.py::test_nothing: no tier*"])


def test_a_test_with_two_tiers_is_refused_at_collection(suite):
    suite.makepyfile(test_x="import pytest\npytestmark = pytest.mark.unit\n\n"
                            "@pytest.mark.sim\ndef test_both():\n    pass\n")
    result = suite.runpytest_inprocess("-p", "no:cacheprovider")
    assert result.ret == pytest.ExitCode.USAGE_ERROR
    result.stderr.fnmatch_lines(["*test_x.py::test_both: sim, unit*"])


@pytest.mark.parametrize("body, what", [
    ("import socket\n    socket.socket(socket.AF_INET, socket.SOCK_DGRAM).close()", "opened a network socket"),
    ("import subprocess\n    subprocess.run(['true'])", "started a process"),
    ("import os\n    os.fork()", "forked"),
])
def test_a_unit_or_sim_test_that_starts_a_process_or_opens_a_socket_fails(suite, body, what):
    suite.makepyfile(test_x=f"import pytest\n\n@pytest.mark.unit\ndef test_u():\n    {body}\n\n"
                            f"@pytest.mark.sim\ndef test_s():\n    {body}\n\n"
                            "@pytest.mark.integration\ndef test_i():\n    pass\n")  # (this test is unit: no real one)
    result = suite.runpytest_inprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=2)
    for tier in ("unit", "sim"):  # in either order: the suite runs its dearer tiers first (conftest.py _COST_ORDER)
        result.stdout.fnmatch_lines([f"*TierViolation: a `{tier}` test {what}*"])


def test_a_mavsdk_instance_left_to_the_garbage_collector_fails_its_own_test(suite):
    suite.makepyfile(test_x="import pytest\nfrom mavsdk.asyncio import ComponentType, Configuration, Mavsdk\n"
                            "KEEP = []\n\n@pytest.mark.integration\ndef test_leaks():\n"
                            "    KEEP.append(Mavsdk(Configuration.create_with_component_type("
                            "ComponentType.GROUND_STATION)))\n\n"
                            "@pytest.mark.integration\ndef test_after():\n    pass\n")
    result = suite.runpytest_inprocess("-p", "no:cacheprovider")
    result.assert_outcomes(passed=2, errors=1)
    result.stdout.fnmatch_lines(["*1 Mavsdk instance(s) outlived the test*"])
