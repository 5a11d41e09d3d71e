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
