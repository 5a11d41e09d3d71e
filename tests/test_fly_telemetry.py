"""telemetry.csv ends on the state the host left the vehicle in (hil.fly.telemetry.TelemetryWriter)."""

from __future__ import annotations

import csv
import dataclasses

import pytest

from hil.fly.telemetry import TelemetryWriter
from hil.vehicle.interface import VehicleStatus

pytestmark = pytest.mark.unit

LANDED = VehicleStatus(mode_name="AUTO.LAND", armed=True, landed_state=1, position_boot_ms=41_000,
                       pos_zup=(0.0, 0.0, 0.0))


def _rows(path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_a_disarm_heard_after_the_last_position_is_the_last_row(tmp_path):
    # the landing ends on the HEARTBEAT that says disarmed; no LOCAL_POSITION_NED came after it (seen on a
    # busy machine: the file ended armed on the ground)
    w = TelemetryWriter(tmp_path / "telemetry.csv", 0.0)
    w.vehicle(1.0, LANDED)
    w.close(final=dataclasses.replace(LANDED, armed=False))
    rows = _rows(tmp_path / "telemetry.csv")
    assert [(r["armed"], r["landed_state"], r["vehicle_t"]) for r in rows] == [("1", "1", "41.000"),
                                                                              ("0", "1", "41.000")]


def test_no_last_row_when_nothing_changed_or_no_vehicle_row_was_written(tmp_path):
    w = TelemetryWriter(tmp_path / "same.csv", 0.0)
    w.vehicle(1.0, LANDED)
    w.close(final=LANDED)
    assert len(_rows(tmp_path / "same.csv")) == 1
    never = TelemetryWriter(tmp_path / "never.csv", 0.0)  # the vehicle never reported a position
    never.close(final=dataclasses.replace(LANDED, armed=False))
    assert _rows(tmp_path / "never.csv") == []
