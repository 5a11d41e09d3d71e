"""A run directory filling up mid-flight (a real 64 KiB tmpfs): the host lands, says so in one line, keeps the rest."""

from __future__ import annotations

import pytest
from fly_support import fly
from instances import flight_slot, held_instance
from small_fs import tmpfs

from hil.rundir.mcap_log import read_records

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_a_full_disk_mid_flight_lands_the_vehicle_with_one_error_line_naming_the_run_directory(tmp_path):
    with tmpfs(tmp_path / "small", size="64k") as small, flight_slot(alone=False), held_instance() as n:
        out = small / "run"
        code, stdout, stderr = fly(out, instance=n, speed=3.0)
        kept = {p.name: p.stat().st_size for p in out.iterdir()}
        records = read_records(out / "session.mcap")  # to its last whole chunk
        flight = (out / "flight.csv").read_text()
    assert code == 1, stderr
    assert "Traceback" not in stderr and "internal error" not in stderr, stderr
    errors = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and stderr.strip().splitlines()[-1] == errors[0], stderr
    assert f"cannot write the run directory {out}" in errors[0] and "No space left on device" in errors[0]
    assert "the vehicle landed" in errors[0], stderr  # the host brought it down, it did not fall or fly on
    assert kept["session.tlog"] > 0 and any(topic == "/session" for topic, _, _ in records)
    assert flight.startswith("t,ref_x") and flight.endswith("\n")  # whole rows only
    assert not [name for name in kept if name.endswith(".tmp")], kept
