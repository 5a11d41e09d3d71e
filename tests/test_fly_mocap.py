"""`hil fly --mocap zenoh`: the emulator's virtual mocap -> `hil bridge` -> vehicle, measured on the bridged state."""

from __future__ import annotations

import os
import re

import pytest

from fly_support import TRIAL, assert_valid_run_dir, fly, flight_rows

pytestmark = [pytest.mark.integration, pytest.mark.slow]  # starts processes: `make test-fast` skips it


def test_session_on_bridged_mocap_completes_and_records_the_mocap(tmp_path, instance):
    out = tmp_path / "run"
    code, _, stderr = fly(out, "--mocap", "zenoh", instance=instance, speed=4.0)
    assert code == 0, stderr
    m = assert_valid_run_dir(out)
    assert m["fly"]["result"] == "completed" and m["samples"] == 280 and m["fly"]["measured"] == "mocap"
    tele = (out / "telemetry.csv").read_text().splitlines()
    mocap = [ln for ln in tele if ",mocap," in ln]
    assert len(mocap) > 100 * 9.31  # the bridge's state at the 120 Hz mocap rate, recorded raw
    # measured positions come from mocap: they track the placed reference to within centimetres
    rows = flight_rows(out)
    assert max(abs(r[4] - r[1]) + abs(r[6] - r[3]) for r in rows) < 0.1
    # both children were started, logged and stopped
    for name, pattern in (("emulator.log", r"emulate: ready"), ("bridge.log", r"bridge: ready")):
        assert re.search(pattern, (out / name).read_text())
    for pid in re.findall(r"\(.*pid (\d+)\)", stderr):
        with pytest.raises(ProcessLookupError):
            os.kill(int(pid), 0)
    assert TRIAL in (out / "report.md").read_text()
