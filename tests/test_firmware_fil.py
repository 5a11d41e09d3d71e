"""Firmware in the loop (development check): the real controllers flying our dynamics vs firmware_model.

Needs a crazyflie-firmware checkout in $CF_FIRMWARE_DIR and gcc (tools/firmware_build.py
compiles it); skipped otherwise, since CI runs the golden vectors instead
(test_firmware_golden.py). $CF_FIRMWARE_TAG names the checkout's release (default 2026.08;
firmware_model/crazyflie/release.py), which the model then emulates. Target (issue 13):
tracks within 0.1 mm.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware_model.crazyflie.release import DEFAULT_RELEASE, RELEASES

FW = os.environ.get("CF_FIRMWARE_DIR")
TAG = os.environ.get("CF_FIRMWARE_TAG", DEFAULT_RELEASE)
pytestmark = [
    pytest.mark.integration,
    pytest.mark.skipif(not FW or shutil.which("gcc") is None, reason="needs $CF_FIRMWARE_DIR and gcc"),
]


@pytest.fixture(scope="module")
def fil():
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))
    import firmware_build
    import firmware_fil

    return firmware_fil, firmware_build.Firmware(Path(FW)), firmware_fil.release_params(TAG)


@pytest.mark.parametrize("controller", ["pid", "mellinger", "lee"])
def test_saturating_z_step_tracks_the_real_firmware_within_0_1_mm(fil, controller):
    if controller not in RELEASES[TAG].controllers:
        pytest.skip(f"{controller} is not in {TAG}")
    mod, fw, params = fil
    rows = np.zeros((1500, 10))
    rows[:, 2] = 1.0
    rows[100:, 2] = 2.0
    real = mod.fly(fw, controller, (0.0, 0.0, 1.0), rows, params=params)
    model = mod.fly(None, controller, (0.0, 0.0, 1.0), rows, params=params)
    if TAG == "2023.02" and controller == "mellinger":
        # its 1.25 N/m command runs past the 60 g scale of 2023's battery law, which then turns down:
        # the motors stop and it falls, on the firmware as on the model (docs/fidelity.md)
        assert real[-1, 2] < 0.5
    else:
        assert real[:, 2].max() > 1.9  # it flew the step
    assert np.abs(real - model).max() < 1e-4


def test_lee_wanders_after_a_step_as_the_real_firmware_does(fil):
    """Issue 23 item 6: emulated lee 'creeps' for ~25 s after a 60 mm x step. The firmware's does the same.

    controller_lee.c has no position integrator: z sags 7.8 mm under the hover, and x wanders
    55-65 mm around the 60 mm target for the whole 30 s (the 8-bit motor limit cycle), on the
    firmware as on the model. The two runs agree to 0.01 mm for 10.7 s, then the limit cycle turns a
    float32 rounding into different paths with the same statistics.
    """
    mod, fw, params = fil
    if "lee" not in RELEASES[TAG].controllers:
        pytest.skip(f"lee is not in {TAG}")
    rows = np.zeros((30000, 10))
    rows[:, 2] = 1.0
    rows[1000:, 0] = 0.06
    real = mod.fly(fw, "lee", (0.0, 0.0, 1.0), rows)
    model = mod.fly(None, "lee", (0.0, 0.0, 1.0), rows)
    assert np.abs(real[:10000] - model[:10000]).max() < 1e-4
    for a in (real, model):
        x, z = a[3000:, 0], a[3000:, 2]
        assert abs(x.mean() - 0.060) < 0.0005 and 0.004 < x.max() - x.min() < 0.012
        assert abs(z.mean() - 0.99225) < 0.0005  # the sag: no z integrator either
    assert abs(real[3000:, 0].mean() - model[3000:, 0].mean()) < 1e-4
    assert abs(real[3000:, 0].std() - model[3000:, 0].std()) < 0.25 * real[3000:, 0].std()
