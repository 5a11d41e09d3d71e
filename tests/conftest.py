"""Shared test set-up: a non-interactive plotting backend for every test process, and emulator instances."""

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from instances import flight_slot, held_instance  # noqa: E402


def pytest_runtest_logreport(report):
    """With $KICKFLIGHT_FAILURES set, append each failing test's id to that file as it fails: `make test` reads it
    when MAVSDK's gRPC threads abort the process, and runs the phase again only when nothing had failed."""
    path = os.environ.get("KICKFLIGHT_FAILURES")
    if path and report.failed:
        with open(path, "a") as fh:
            fh.write(f"{report.nodeid} ({report.when})\n")


@pytest.fixture
def fifo(tmp_path):
    """Return the path of a named pipe no one writes to (a reader that opens it blocking hangs)."""
    path = tmp_path / "pipe"
    os.mkfifo(path)
    return str(path)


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


@pytest.fixture(autouse=True)
def _flight_slot(request):
    """A `hil fly` test holds the flights' lock while it runs: exclusively when marked ``solo`` or ``bridge``,
    else shared. (Module fixtures that fly take it themselves: they are set up before this one.)"""
    if request.node.get_closest_marker("flight") is None:
        yield
        return
    alone = any(request.node.get_closest_marker(m) is not None for m in ("solo", "bridge"))
    with flight_slot(alone=alone):
        yield


# Modules whose tests start MAVSDK's mavsdk_server: every System() listens on gRPC port 50051 unless told
# otherwise (the unmodified examples are not), so two at once would talk to each other's vehicle; and gRPC's
# threads left in a long-lived worker aborted it later ("Fatal Python error: Aborted"). `make test` runs
# them (marker ``mavsdk``) in a process of their own, one at a time.
_MAVSDK_MODULES = {"test_emulate_mavsdk", "test_emulate_global", "test_pytest_plugin"}


def _module_scoped(item) -> bool:
    """True when the test uses a module-scoped fixture (built once per worker that runs one of its tests)."""
    defs = getattr(item, "_fixtureinfo", None)
    return defs is not None and any(d.scope == "module" for fd in defs.name2fixturedefs.values() for d in fd)


def pytest_collection_modifyitems(config, items):
    """Mark every `hil fly` test ``flight`` and the MAVSDK ones ``mavsdk``, and group tests for the workers
    (``--dist loadgroup``). A module's tests stay together (its module fixtures are built once), except the
    `hil fly` tests that use none: each of those goes to whichever worker is free, so the long ones (a
    real-time Crazyflie session, 40-70 s) do not queue behind each other on one worker.

    Two flights may then run at once: ages are measured on the vehicle's clock as observed
    (hil.session.scheduler.SessionClock.observed_at), so a sped-up emulator starved by the other worker is not
    stale. Not beside a test marked ``solo`` (fixture ``_flight_slot``), whose assertions measure the flight
    against a reference. The flights on the mocap bridge (marker ``bridge``) are another matter: the bridge
    is a process in the vehicle's control loop that a sped-up vehicle does not wait for, so a starved bridge
    is a late estimate (beside another flight at 4x: the estimate timeout, 60 ms of host time; the vehicle
    sank out of the fence; at 3x a feedforward flight diverged by 0.8 m). They are solo too, share one group,
    fly at 3x, and take roomy failsafe timeouts unless the failsafe is what they test."""
    for item in items:
        module = item.module.__name__
        if module in _MAVSDK_MODULES:
            item.add_marker(pytest.mark.xdist_group("mavsdk"))
            item.add_marker(pytest.mark.mavsdk)
        elif module.startswith("test_fly_"):
            item.add_marker(pytest.mark.flight)
            if item.get_closest_marker("bridge") is not None:
                item.add_marker(pytest.mark.xdist_group("bridge"))
            elif _module_scoped(item):
                item.add_marker(pytest.mark.xdist_group(module))
        else:
            item.add_marker(pytest.mark.xdist_group(module))
