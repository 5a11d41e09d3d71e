"""The firmware-name <-> gain tables all derive from the controllers' one declaration, and equal the served TOC."""

import types
from pathlib import Path
from types import SimpleNamespace

import pytest

from firmware_model.crazyflie.controllers import _registry, lee, mellinger, pid
from firmware_model.crazyflie.firmware_params import FIRMWARE_PARAMS, firmware_names
from firmware_model.crazyflie.gains import FirmwareParam
from firmware_model.crtp.names import param_specs

TOC_FILE = Path(__file__).parent / "data" / "crtp_param_toc.txt"


def _golden() -> list[tuple[str, int, tuple[str, str] | None]]:
    rows = []
    for line in TOC_FILE.read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        name, type_byte, *held = line.split()
        rows.append((name, int(type_byte, 16), (held[0], held[1]) if held else None))
    return rows


def _served() -> list[tuple[str, int, tuple[str, str] | None]]:
    """Return the TOC the CRTP server builds, each gain parameter with the (controller, gain) a write reaches."""
    writes: list[tuple[str, str]] = []
    v = SimpleNamespace(supervisor=SimpleNamespace(), high_level=SimpleNamespace(), en_high_level=0,
                        controller_type=lambda: 0, set_controller_type=lambda x: None,
                        estimator_type=lambda: 2, set_estimator_type=lambda x: None, reset_estimation=lambda x: None,
                        ring_effect=6, led_bitmask=0, health=SimpleNamespace(), task_dump=SimpleNamespace(),
                        set_imu_angle=lambda n, x: None,
                        gain=lambda c, g: 0.0, set_gain=lambda c, g, x: writes.append((c, g)))
    rows = []
    for spec in param_specs(v):
        writes.clear()
        if spec.set is not None and spec.group not in ("stabilizer", "commander", "hlCommander", "supervisor",
                                                       "kalman", "health", "system"):
            spec.set(1.0)
        rows.append((f"{spec.group}.{spec.name}", spec.type_byte, writes[0] if writes else None))
    return rows


@pytest.mark.unit
def test_the_served_param_toc_keeps_its_order_types_and_gains():
    assert _served() == _golden()


@pytest.mark.unit
def test_firmware_params_is_the_toc_gain_table():
    held = {}
    for name, _, gain in _golden():
        if gain is not None:
            held.setdefault(gain[0], {})[name] = gain[1]
    assert {c: dict(t) for c, t in FIRMWARE_PARAMS.items()} == held


@pytest.mark.unit
def test_firmware_names_lists_a_gains_parameters_in_toc_order():
    for name, _, gain in _golden():
        if gain is not None:
            assert name in firmware_names(*gain)
    assert list(firmware_names("pid", "CF_PID_XY_KP")) == ["posCtlPid.xKp", "posCtlPid.yKp"]
    assert list(firmware_names("lee", "CF_LEE_KR_XY")) == ["ctrlLee.KR_x", "ctrlLee.KR_y"]
    assert list(firmware_names("pid", "CF_PID_POS_FC")) == []  # fixed at compile time in the firmware


@pytest.mark.unit
def test_a_firmware_parameter_naming_no_gain_of_its_controller_is_refused():
    typo = types.SimpleNamespace(**vars(lee))
    typo.FIRMWARE = lee.FIRMWARE + (FirmwareParam("ctrlLee.Kpos_Pw", "CF_LEE_KP_W"),)
    with pytest.raises(ValueError, match="lee: firmware parameter ctrlLee.Kpos_Pw holds unknown gain 'CF_LEE_KP_W'"):
        _registry((pid, mellinger, typo))
    twice = types.SimpleNamespace(**vars(lee))
    twice.FIRMWARE = lee.FIRMWARE + lee.FIRMWARE[:1]
    with pytest.raises(ValueError, match="lee: firmware parameter ctrlLee.KR_x is listed twice"):
        _registry((pid, mellinger, twice))
