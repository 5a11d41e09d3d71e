"""`hil fly --mocap zenoh`: the emulator's virtual mocap -> `hil bridge` -> vehicle, measured on the bridged state."""

from __future__ import annotations

import os
import re

import pytest
from fly_support import TRIAL, assert_valid_run_dir, flight_rows, fly, roomy_profile
from instances import flight_slot

from firmware_model.wire.ready import BRIDGE_READY, EMULATE_READY
from hil.fly.children import bridge_argv, emulator_argv

# starts processes: `make test-fast` skips it; on the mocap bridge: one such flight at a time, at 3x (conftest.py)
pytestmark = [pytest.mark.slow, pytest.mark.bridge]
SPEED = 3.0


@pytest.fixture(scope="module")
def bridged(tmp_path_factory, module_instance):
    """One signed session on bridged mocap, read by the two tests below (unsigned ones: test_fly_by_url...
    here and the ``watched`` flight of test_fly_observe)."""
    base = tmp_path_factory.mktemp("bridged")
    key = base / "key.hex"
    key.write_text(os.urandom(32).hex() + "\n")
    out = base / "run"
    with flight_slot(alone=True):  # a module fixture: set up before the tests' own _flight_slot
        code, _, stderr = fly(out, "--mocap", "zenoh", "--signing-key", str(key), "--profile", roomy_profile(base),
                              instance=module_instance, speed=SPEED)
    return out, code, stderr


@pytest.mark.e2e
def test_session_on_bridged_mocap_completes_and_records_the_mocap(bridged):
    out, code, stderr = bridged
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
    for name, ready in (("emulator.log", EMULATE_READY), ("bridge.log", BRIDGE_READY)):
        assert ready in (out / name).read_text()
    for pid in re.findall(r"\(.*pid (\d+)\)", stderr):
        with pytest.raises(ProcessLookupError):
            os.kill(int(pid), 0)
    assert TRIAL in (out / "report.md").read_text()


@pytest.mark.e2e
def test_signed_session_on_bridged_mocap_flies(bridged):
    # issue 14: the bridge child got no key, the signed vehicle dropped every estimate, fly never flew
    out, code, stderr = bridged
    assert code == 0, stderr
    m = assert_valid_run_dir(out)
    assert m["fly"]["result"] == "completed" and m["fly"]["measured"] == "mocap"
    assert "badsig 0;" in (out / "emulator.log").read_text()  # nothing of ours was refused


@pytest.mark.e2e
def test_fly_by_url_takes_the_hosts_zenoh_config(tmp_path, instance):
    # issue 14: fly with a real vehicle and --mocap zenoh could not be given a config (no TLS, no ACL possible)
    import subprocess

    from fly_support import ROOT, Running, env, hil

    from firmware_model.wire.zenoh_session import loopback_config_text

    port = 17600 + 2 * instance
    cfgs = {"emu": dict(listen=[f"tcp/127.0.0.1:{port}"]),
            "bridge": dict(listen=[f"tcp/127.0.0.1:{port + 1}"], connect=[f"tcp/127.0.0.1:{port}"]),
            "host": dict(connect=[f"tcp/127.0.0.1:{port}", f"tcp/127.0.0.1:{port + 1}"])}
    paths = {}
    for role, endpoints in cfgs.items():
        paths[role] = tmp_path / f"{role}.json5"
        paths[role].write_text(loopback_config_text(**endpoints))
    children = []
    try:
        # in lockstep, as hil fly runs it: at load 10 the starved bridge let the free-running vehicle lose its
        # estimate ("no local position"); in lockstep the vehicle waits for the bridge's estimates too
        for argv, ready in ((emulator_argv(instance=instance, mocap="zenoh", zenoh_config=str(paths["emu"]),
                                           speed=SPEED, lockstep=True), EMULATE_READY),
                            (bridge_argv(instance=instance, zenoh_config=str(paths["bridge"]), speed=SPEED),
                             BRIDGE_READY)):
            log = open(tmp_path / f"{ready.split(':')[0]}.log", "w")
            proc = subprocess.Popen(argv, cwd=ROOT, env=env(), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                    stderr=log, text=True)
            log.close()
            children.append(proc)
            assert proc.stdout.readline().startswith(ready)
        out = tmp_path / "run"
        with Running(hil("fly", TRIAL, "--vehicle", f"udpin:0.0.0.0:{14540 + instance}", "--mocap", "zenoh",
                         "--instance", str(instance), "--zenoh-config", str(paths["host"]), "--out", str(out),
                         "--profile", roomy_profile(tmp_path))) as run:
            code, _, stderr = run.finish(120)
    finally:
        for proc in children:
            proc.terminate()
            proc.wait(10)
    assert code == 0, stderr
    m = assert_valid_run_dir(out)
    assert m["fly"]["measured"] == "mocap" and m["samples"] == 280


@pytest.mark.unit
@pytest.mark.parametrize("extra, why", [
    (["--vehicle", "udpin:0.0.0.0:14540"], "--zenoh-config: only with --mocap zenoh"),
    (["--vehicle", "emulated", "--mocap", "zenoh"], "--zenoh-config: with --vehicle emulated"),
])
def test_fly_zenoh_config_misuse_is_exit_2(tmp_path, capsys, extra, why):
    from hil.cli import main

    cfg = tmp_path / "z.json5"
    cfg.write_text("{}")
    assert main(["fly", TRIAL, "--zenoh-config", str(cfg), *extra]) == 2
    assert capsys.readouterr().err.startswith(f"error: {why}")


@pytest.mark.e2e
def test_a_bridge_crash_lands_the_vehicle_instead_of_losing_it(tmp_path, instance):
    # issue 14: the bridge's death was "vehicle lost": no landing, the emulator stopped in the air
    import signal

    from fly_support import Running, hil

    out = tmp_path / "run"
    with Running(hil("fly", TRIAL, "--vehicle", "emulated", "--instance", str(instance), "--speed", f"{SPEED:g}",
                     "--mocap", "zenoh", "--out", str(out), "--profile", roomy_profile(tmp_path))) as run:
        pid = int(run.wait_line(r"started the mocap bridge \(pid (\d+)\)", 60).group(1))
        run.wait_line(r"fly: replay +([2-9]\d)\.\d%", 120)
        os.kill(pid, signal.SIGKILL)
        code, _, stderr = run.finish(90)
    assert code == 1, stderr
    last = stderr.strip().splitlines()[-1]
    # landed, not lost: the cause is the bridge's death (or, on a starved machine, the stale mocap or the
    # fence trips a moment earlier); never "vehicle lost" with the emulator stopped in the air
    assert "the vehicle landed" in last and "emulated vehicle" not in last, last
    m = assert_valid_run_dir(out)
    assert m["fly"]["landed"] is True and m["safety"]["failsafe"]["kind"] in ("helper", "estimate", "fence")
    assert "the mocap bridge was killed by SIGKILL mid-flight" in last or m["safety"]["failsafe"]["kind"] != "helper"
