"""Firmware in the loop (development check): the real controllers flying our dynamics vs firmware_model.

Needs a crazyflie-firmware checkout in $CF_FIRMWARE_DIR and gcc (tools/firmware_build.py
compiles it); skipped otherwise, since CI runs the golden vectors instead
(test_firmware_golden.py). Target (issue 13): tracks within 0.1 mm.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

FW = os.environ.get("CF_FIRMWARE_DIR")
pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(not FW or shutil.which("gcc") is None, reason="needs $CF_FIRMWARE_DIR and gcc"),
]


@pytest.fixture(scope="module")
def fil():
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))
    import firmware_build
    import firmware_fil

    return firmware_fil, firmware_build.Firmware(Path(FW))


@pytest.mark.parametrize("controller", ["pid", "mellinger", "lee"])
def test_saturating_z_step_tracks_the_real_firmware_within_0_1_mm(fil, controller):
    mod, fw = fil
    rows = np.zeros((1500, 10))
    rows[:, 2] = 1.0
    rows[100:, 2] = 2.0
    real = mod.fly(fw, controller, (0.0, 0.0, 1.0), rows)
    model = mod.fly(None, controller, (0.0, 0.0, 1.0), rows)
    assert real[:, 2].max() > 1.9  # it flew the step
    assert np.abs(real - model).max() < 1e-4
