"""`--gains` on a live vehicle: `fly` writes them over PARAM_SET and reads them back; `emulate` boots with them."""

import os

import pytest
from fly_support import Running, fly

from hil.fly.children import emulator_argv

GAINS = '[pid]\n"posCtlPid.xKp" = 1.25\n"posCtlPid.yKp" = 1.25\n"velCtlPid.vzKp" = 30.0\n'  # in the vehicle's bands


def _param_traffic(tlog):
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    sets, echoes = {}, {}
    while (msg := log.recv_match(type=["PARAM_SET", "PARAM_VALUE"])) is not None:
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode().rstrip("\x00")
        (sets if msg.get_type() == "PARAM_SET" else echoes)[name] = msg.param_value
    return sets, echoes


@pytest.mark.e2e
def test_fly_writes_the_gains_over_param_set_and_reads_them_back(tmp_path, instance):
    gains = tmp_path / "g.toml"
    gains.write_text(GAINS)
    out = tmp_path / "run"
    code, _, stderr = fly(out, "--gains", str(gains), instance=instance, speed=5.0)
    # the gains go out before preflight; what the flight does after that is other tests' business (on a
    # starved host a 5x session can trip the 0.2 s estimate failsafe, and lands)
    assert code == 0 or (code == 1 and "the vehicle landed" in stderr), stderr
    assert "fly: 2 gains written to the vehicle and read back" in stderr
    sets, echoes = _param_traffic(out / "session.tlog")
    assert {k: v for k, v in sets.items() if k.startswith("CF_")} == {"CF_PID_XY_KP": 1.25, "CF_PID_VZ_KP": 30.0}
    assert echoes["CF_PID_XY_KP"] == 1.25 and echoes["CF_PID_VZ_KP"] == 30.0


@pytest.mark.integration
def test_fly_refuses_a_gain_outside_the_vehicles_band_before_anything_starts(tmp_path, instance):
    # issue 21: one bound for every command, the band the vehicle accepts over PARAM_SET; before, fly
    # started the emulator, connected and failed only at PARAM_SET (exit 1)
    gains = tmp_path / "g.toml"
    gains.write_text('[pid]\n"posCtlPid.xKp" = 0.5\n"posCtlPid.yKp" = 0.5\n')  # below the vehicle's band (1..4)
    code, _, stderr = fly(tmp_path / "run", "--gains", str(gains), instance=instance, speed=5.0, timeout_s=30)
    assert code == 2 and stderr.startswith("error: ") and "posCtlPid.xKp: 0.5 is outside 1..4" in stderr
    assert "started the emulated vehicle" not in stderr


@pytest.mark.integration
def test_fly_refuses_a_bad_gains_file_before_anything_starts(tmp_path, instance):
    gains = tmp_path / "g.toml"
    gains.write_text('[pid]\n"posCtlPid.xKp" = 1.0\n"posCtlPid.yKp" = 2.0\n')
    code, _, stderr = fly(tmp_path / "run", "--gains", str(gains), instance=instance, speed=5.0, timeout_s=30)
    assert code == 2 and stderr.startswith("error: ") and "one gain for both" in stderr
    assert "started the emulated vehicle" not in stderr


@pytest.mark.integration
def test_emulate_boots_with_the_gains_as_its_parameters(tmp_path, instance):
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    from firmware_model.wire.ports import ports

    gains = tmp_path / "g.toml"
    gains.write_text(GAINS + '\n[lee]\n"ctrlLee.KR_z" = 0.01\n')
    with Running(emulator_argv(instance=instance, gains=str(gains), extra=("--duration", "30"))) as emu:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports(instance).api_target}", source_system=255)
        try:
            assert conn.wait_heartbeat(timeout=60) is not None
            got = {}
            for name in ("CF_PID_XY_KP", "CF_PID_VZ_KP", "CF_LEE_KR_Z", "CF_PID_Z_KP"):
                conn.mav.param_request_read_send(conn.target_system, 1, name.encode(), -1)
                msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
                got[msg.param_id.rstrip("\x00")] = round(msg.param_value, 6)
        finally:
            conn.close()
        emu.proc.terminate()
    assert got == {"CF_PID_XY_KP": 1.25, "CF_PID_VZ_KP": 30.0, "CF_LEE_KR_Z": 0.01, "CF_PID_Z_KP": 2.0}
