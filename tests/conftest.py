"""Shared test set-up: a non-interactive plotting backend, emulator instances, and the suite's cost tiers.

Every test declares exactly one tier (pytest.ini markers in pyproject.toml), in its module's ``pytestmark`` or
on the test itself; collection fails otherwise, so a new test cannot drift into no tier or two:

- ``unit``: no process, no socket, no simulation over about a second (`make test-fast`);
- ``sim``: an in-process simulation (the flight stack, a session against the vehicle core);
- ``integration``: one process of ours (emulator, bridge, gateway, a CLI run) or real sockets;
- ``e2e``: whole `hil fly` sessions (host, emulator, and the bridge when on mocap).

``unit`` and ``sim`` tests are held to it while they run: starting a process (subprocess, fork) or opening an
IPv4/IPv6 socket there fails the test naming the tier to move it to.
"""

import os
import socket
import subprocess
import sys

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

# matplotlib builds its font cache with fc-list (a process) on first use: now, before any tier guard
import matplotlib.font_manager  # noqa: E402, F401
from hypothesis import settings  # noqa: E402
from instances import flight_slot, held_instance  # noqa: E402

# The suite draws the same Hypothesis examples on every run, so a green run stays green on a clean
# clone and a red one is red again on the next try (a random draw once found a subnormal vehicle mass
# in CI, 5e-324 kg, fixed in firmware_model/crazyflie/params.py). New ground is searched on purpose:
# `pytest --hypothesis-profile=explore tests/test_safety_fuzz.py` draws fresh examples, and
# `python -m bench fuzz` generates 10^5 files.
settings.register_profile("suite", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False)
settings.load_profile("suite")

TIERS = ("unit", "sim", "integration", "e2e")


def pytest_configure(config):
    """Before the workers start: fill numba's cache once (firmware_model/crazyflie/warm.py), so the processes
    the tests start load the kernels instead of each compiling them (a clean clone has no cache: 25 s of CPU
    once here, against 15-25 s in each of the first processes). Only for a run of every tier: `make test-fast`
    starts no process that flies."""
    if hasattr(config, "workerinput") or config.option.markexpr:
        return
    from firmware_model.crazyflie.warm import warm  # lazy: numba compiles here, only for a whole-suite run
    from hil.scoring.dtw import warm_up as warm_dtw  # every `hil fly` scores with it

    warm()
    warm_dtw()


IN_PROCESS = ("unit", "sim")


def tier_of(item) -> list[str]:
    """Return the tiers ``item`` is marked with (exactly one in a valid suite)."""
    return sorted({m.name for m in item.iter_markers() if m.name in TIERS})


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


class TierViolation(AssertionError):
    """An in-process test (``unit``/``sim``) started a process or opened a network socket."""


@pytest.fixture(autouse=True)
def _tier_guard(request, monkeypatch):
    """Hold a ``unit`` or ``sim`` test to its tier: no subprocess, no fork, no IPv4/IPv6 socket."""
    tiers = tier_of(request.node)
    if not tiers or tiers[0] not in IN_PROCESS:
        yield
        return
    tier = tiers[0]

    def refuse(what: str):
        raise TierViolation(f"a `{tier}` test {what}: mark it `integration` (tests/conftest.py)")

    real_init = socket.socket.__init__

    def guarded_socket(self, family=-1, *args, **kwargs):
        if family in (socket.AF_INET, socket.AF_INET6) or (family == -1 and not args and "fileno" not in kwargs):
            refuse("opened a network socket")
        real_init(self, family, *args, **kwargs)

    monkeypatch.setattr(socket.socket, "__init__", guarded_socket)
    monkeypatch.setattr(subprocess.Popen, "__init__", lambda self, *a, **k: refuse(f"started a process {a[:1]}"))
    monkeypatch.setattr(os, "fork", lambda: refuse("forked"))
    monkeypatch.setattr(os, "posix_spawn", lambda *a, **k: refuse("spawned a process"))
    yield


@pytest.fixture(autouse=True)
def _no_mavsdk_outlives_its_test():
    """Fail the test that leaves a MAVSDK instance undestroyed, instead of an abort at some later test.

    A Mavsdk left to the garbage collector with its System and plugins (a failed test's traceback holds them
    in one reference cycle) is finalised after the collector has cleared its weak set of children, so
    ``mavsdk_destroy`` finds a System still referenced and MAVSDK 4 aborts the process on purpose
    (``MavsdkImpl::abort_if_references_outlive_us``: "Fatal Python error: Aborted", "Garbage-collecting").
    Held in ``async with Mavsdk(...)`` it is destroyed, Systems first, on a failure too.
    """
    yield
    native = sys.modules.get("mavsdk.mavsdk")  # only where a test imported MAVSDK
    live = list(getattr(native, "_live_instances", ())) if native is not None else []
    for sdk in live:
        sdk.destroy()  # now, while its Systems are alive to be released first
    assert not live, f"{len(live)} Mavsdk instance(s) outlived the test: hold each in `async with Mavsdk(...)`"


@pytest.fixture(autouse=True)
def _flight_slot(request):
    """An ``e2e`` test holds the flights' lock while it runs: exclusively when marked ``solo`` or ``bridge``,
    else shared. Module fixtures that fly take it themselves (they are set up before this one), so a test that
    only reads such a flight (``_reads_a_module_flight``) takes none: it is no more load than the integration
    tests that run beside any flight, and taking it, it waited for flights to land (exclusive: every other
    flight, 48 s of setup seen; shared: each solo or bridge flight, 91-109 s seen under load 12)."""
    if request.node.get_closest_marker("e2e") is None or _reads_a_module_flight(request):
        yield
        return
    alone = any(request.node.get_closest_marker(m) is not None for m in ("solo", "bridge"))
    with flight_slot(alone=alone):
        yield


def _reads_a_module_flight(request) -> bool:
    """True for a test with a module-scoped fixture and no ``instance`` of its own: it flies nothing itself."""
    return "instance" not in request.fixturenames and _module_scoped(request.node)


def _module_scoped(item) -> bool:
    """True when the test uses a module-scoped fixture (built once per worker that runs one of its tests)."""
    defs = getattr(item, "_fixtureinfo", None)
    return defs is not None and any(d.scope == "module" for fd in defs.name2fixturedefs.values() for d in fd)


# The order work is handed to the workers (xdist hands out groups in collection order): the longest first, so
# none starts last and runs alone. The bridge flights go first of all: they hold every other flight off
# (``_flight_slot``), and so do the solo ones: the other workers spend that time on the long tests that are
# not flights.
_COST_ORDER = (("bridge",), ("solo",), ("slow", "integration"), ("slow",), ("e2e",), ("integration",), ("sim",),
               ("unit",))


def _cost_rank(item) -> int:
    """The place of ``item`` in _COST_ORDER: the first entry all of whose markers it has."""
    names = {m.name for m in item.iter_markers()}
    return next(i for i, entry in enumerate(_COST_ORDER) if names.issuperset(entry))


def pytest_collection_modifyitems(config, items):
    """Refuse a test with no tier or two; group and order tests for the workers (``--dist loadgroup``).

    Tests that share a module-scoped fixture stay together on one worker (the fixture is built once); the
    flights on the mocap bridge share one group (and the ``bridge`` flight lock, fixture ``_flight_slot``);
    every other test goes to whichever worker is free. The longest go first (_COST_ORDER).
    """
    wrong = [f"{item.nodeid}: {', '.join(tier_of(item)) or 'no tier'}" for item in items if len(tier_of(item)) != 1]
    if wrong:
        raise pytest.UsageError("every test needs exactly one of the tiers " + ", ".join(TIERS)
                                + " (tests/conftest.py):\n  " + "\n  ".join(wrong))
    for item in items:
        if item.get_closest_marker("bridge") is not None:
            item.add_marker(pytest.mark.xdist_group("bridge"))
        elif _module_scoped(item):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
    items.sort(key=_cost_rank)  # stable: a module's tests keep their order
