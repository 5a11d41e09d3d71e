"""Shared test set-up: a non-interactive plotting backend for every test process, and emulator instances."""

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from instances import held_instance  # noqa: E402


@pytest.fixture
def instance():
    """A free emulator instance number (11-39), exclusive to this test while it runs."""
    with held_instance() as n:
        yield n


@pytest.fixture(scope="module")
def module_instance():
    """A free emulator instance number held for a whole module (for module-scoped emulator fixtures)."""
    with held_instance() as n:
        yield n


# Modules whose tests start MAVSDK's mavsdk_server: every System() listens on gRPC port 50051 unless told
# otherwise (the unmodified examples are not), so two at once would talk to each other's vehicle; and gRPC's
# threads left in a long-lived worker aborted it later ("Fatal Python error: Aborted"). `make test` runs
# them (marker ``mavsdk``) in a process of their own, one at a time.
_MAVSDK_MODULES = {"test_emulate_mavsdk", "test_emulate_global", "test_pytest_plugin"}


def pytest_collection_modifyitems(config, items):
    """Mark every `hil fly` test ``flight`` (`make test` runs them alone, after the rest) and group tests for
    the two workers (``--dist loadgroup``): a module's tests stay together (its
    module fixtures are built once), and every `hil fly` module shares one group, so two full flight sessions
    (host, emulator, bridge) never compete for the two cores: they are the tests a starved host fails."""
    for item in items:
        module = item.module.__name__
        group = "fly" if module.startswith("test_fly_") else "mavsdk" if module in _MAVSDK_MODULES else module
        item.add_marker(pytest.mark.xdist_group(group))
        if module.startswith("test_fly_"):
            item.add_marker(pytest.mark.flight)
        if module in _MAVSDK_MODULES:
            item.add_marker(pytest.mark.mavsdk)
