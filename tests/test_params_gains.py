"""Issue 21 item 7: params.json records the gains in force under --gains (simulate and campaign).

Before: both wrote the default gains into params.json and `hil report` said "all at their
defaults" while the MSE showed the --gains were used.
"""

from __future__ import annotations

import json

import pytest

from hil.cli import main

pytestmark = pytest.mark.timeout(120)
GAINS = '[pid]\n"posCtlPid.xKp" = 3.0\n"posCtlPid.yKp" = 3.0\n"posCtlPid.zKp" = 1.5\n'


@pytest.mark.integration
@pytest.mark.parametrize("command", ["simulate", "campaign"])
def test_params_json_and_report_show_the_gains_flown_with(tmp_path, capsys, command):
    g = tmp_path / "GAINS.toml"
    g.write_text(GAINS)
    out = tmp_path / "out"
    argv = (["simulate", "S2-T4", "--controller", "pid", "--out", str(out)] if command == "simulate" else
            ["campaign", "S2-T4", "--controllers", "pid", "--out", str(out), "--no-plots"])
    assert main([*argv, "--gains", str(g)]) == 0
    run = out if command == "simulate" else next(p.parent for p in out.rglob("params.json"))
    params = json.loads((run / "params.json").read_text())
    assert params["params"]["CF_PID_XY_KP"] == 3.0 and params["params"]["CF_PID_Z_KP"] == 1.5
    assert params["defaults"]["CF_PID_XY_KP"] == 2.0
    capsys.readouterr()
    assert main(["report", str(run)]) == 0
    said = capsys.readouterr().out
    assert "2 differ from the defaults" in said and "CF_PID_XY_KP = 3 (default 2)" in said, said
    assert "all at their defaults" not in said
