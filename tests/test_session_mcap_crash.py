"""A session.mcap cut short by a crash (kill -9: no summary) is read by hil, `hil view` and the README's recipe,
and `hil report DIR` rewrites it complete; an empty or damaged one is one `error:` line naming it (exit 2)."""

from __future__ import annotations

import os
import re
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from fly_support import kill_9_after

from hil.cli import main
from hil.rundir.mcap_log import SESSION_MCAP, read_records

ROOT = Path(__file__).resolve().parents[1]

WRITER = textwrap.dedent(
    """
    import sys, time
    from hil.rundir.mcap_log import McapLog
    log = McapLog(sys.argv[1] + "/session.mcap", metadata={"trajectory": "S3-T3"})
    log.record("/session", time.time_ns(), {"trajectory": "S3-T3", "controller": "pid", "mode": "position",
               "vehicle": "emulated", "fence": {"min": [-1, -1, 0], "max": [1, 1, 2], "margin": 0.1},
               "reference": [[0.0, 0.0, 0.0, 1.0]]})
    start = time.monotonic()
    print(start, flush=True)
    k = 0
    while True:
        t = time.monotonic() - start
        log.record("/vehicle/attitude", time.time_ns(), {"t": t, "q": [1.0, 0.0, 0.0, 0.0]})
        log.record("/vehicle/local_position", time.time_ns(), {"t": t, "pos": [0.0, 0.0, 1.0], "vel": [0, 0, 0]})
        k += 1
        time.sleep(0.002)
    """
)


def _readme_recipe() -> str:
    text = (ROOT / "README.md").read_text()
    m = re.search(r"```python\n( *import struct\n\n *from mcap\.exceptions import EndOfFile.*?)```", text, re.S)
    assert m, "README: the session.mcap Python recipe is gone"
    return textwrap.dedent(m.group(1).rstrip(" "))


def _run_recipe(path: Path) -> list[tuple[str, int]]:
    """Run the README's recipe as written, on ``path``; return (topic, log time) of what it printed."""
    code = _readme_recipe().replace('"session.mcap"', repr(str(path)))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return [(line.split(" ")[0], int(line.split(" ")[1])) for line in out.stdout.splitlines()]


@pytest.mark.integration
def test_a_killed_sessions_mcap_is_read_to_its_last_closed_chunk_and_report_completes_it(tmp_path, capsys):
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    d = tmp_path / "run"
    d.mkdir()
    killed_at = kill_9_after(WRITER, str(d), 2.6)
    path = d / SESSION_MCAP
    with open(path, "rb") as fh:  # the plain seeking read wants the summary a crash never wrote
        with pytest.raises(McapError):
            list(make_reader(fh).iter_messages())

    records = read_records(path)
    positions = [doc for topic, _, doc in records if topic == "/vehicle/local_position"]
    assert records[0][0] == "/session" and len(positions) > 200
    assert positions[-1]["t"] >= killed_at - 1.0 - 0.3  # at most the chunk in progress (FLUSH_S = 1 s) is lost
    # Foxglove's channels are cut at the same chunk: one pose per position, the fence written at the start
    topics = [topic for topic, _, _ in records]
    assert topics.count("/vehicle/pose") == topics.count("/tf") == len(positions) and topics.count("/fence") == 1

    recipe = _run_recipe(path)
    assert len(recipe) == len(records) and recipe[-1][1] == max(w for _, w, _ in records)

    from hil.view.server import load_run

    assert load_run(d).count("/vehicle/local_position") == len(positions)  # `hil view DIR` shows it

    assert main(["report", str(d)]) == 2  # no flight.csv: the report cannot render, the file is completed first
    err = capsys.readouterr()
    assert f"{path}: completed" in err.out and f"{len(records)} messages" in err.out, err
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == len(records)
        assert len(summary.chunk_indexes) >= 1
        got = [(ch.topic, m.log_time, m.data) for _, ch, m in reader.iter_messages()]
    assert [(t, w) for t, w, _ in got] == [(t, w) for t, w, _ in records]
    assert read_records(path) == records
    from foxglove_check import check_poses, read_session

    assert check_poses(read_session(path))["/vehicle/pose"] == len(positions)  # completed: Foxglove's schemas hold
    assert main(["report", str(d)]) == 2  # a complete file is left alone
    assert "completed" not in capsys.readouterr().out


@pytest.mark.integration
def test_a_file_cut_anywhere_in_its_last_chunk_is_read_to_the_chunk_before(tmp_path):
    from hil.rundir.mcap_log import McapLog

    whole = tmp_path / "whole.mcap"
    log = McapLog(whole)
    ends = []
    for k in range(600):
        log.record("/setpoint", 1_000_000 + k, {"t": k / 100, "pos": [0.0, 0.0, k / 100], "vel": None, "acc": None,
                                                "yaw": 0.0})
        if k % 200 == 199:
            log.flush()  # closes a chunk, as FLUSH_S does in a flight
            ends.append(whole.stat().st_size)
    log.close()
    data = whole.read_bytes()
    opcode, length = struct.unpack_from("<BQ", data, ends[1])
    assert opcode == 0x06  # the third chunk starts where the second one's message indexes end
    chunk_end = ends[1] + 9 + length
    for cut in (ends[1] + 1, ends[1] + 9, ends[1] + 100, (ends[1] + chunk_end) // 2, chunk_end - 1):
        path = tmp_path / f"cut{cut}.mcap"
        path.write_bytes(data[:cut])
        topics = [topic for topic, _, _ in read_records(path)]
        # each setpoint's Foxglove pose is written with it, in its chunk: a cut never parts them
        assert topics.count("/setpoint") == topics.count("/setpoint/pose") == 400 and len(topics) == 800, cut
        assert len(_run_recipe(path)) == 800, cut


@pytest.mark.integration
@pytest.mark.parametrize("content", [b"", b"not an mcap file at all\n" * 10, b"\x89MCAP0\r\n" + b"\xff" * 64])
def test_hil_view_on_an_empty_or_damaged_session_mcap_is_one_error_naming_it(tmp_path, content):
    d = tmp_path / "run"
    d.mkdir()
    (d / SESSION_MCAP).write_bytes(content)
    out = subprocess.run([sys.executable, "-m", "hil", "view", str(d), "--view-port", "0"], capture_output=True,
                         text=True, timeout=60, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(d / SESSION_MCAP) in lines[0], out.stderr


@pytest.mark.integration
@pytest.mark.slow
def test_hil_fly_killed_mid_flight_leaves_a_session_mcap_that_reads_and_completes(tmp_path, capsys):
    import signal
    import time

    from fly_support import Running, hil
    from instances import flight_slot, held_instance
    from mcap.reader import make_reader

    out = tmp_path / "run"
    with flight_slot(alone=False), held_instance() as n:
        with Running(hil("fly", "S3-T3", "--vehicle", "emulated", "--instance", str(n), "--speed", "2",
                         "--out", str(out))) as run:
            run.wait_line(r"fly: replay  +[1-9]\d?\.\d%", 120)  # in the air, replaying
            time.sleep(1.5)
            os.kill(run.proc.pid, signal.SIGKILL)
            assert run.proc.wait(30) == -signal.SIGKILL
    path = out / SESSION_MCAP
    records = read_records(path)
    topics = {topic for topic, _, _ in records}
    assert {"/session", "/setpoint", "/flight", "/vehicle/local_position"} <= topics, topics
    assert len(_run_recipe(path)) == len(records)
    assert main(["report", str(out)]) == 2  # no metrics.json: the run never finished
    assert f"{len(records)} messages" in capsys.readouterr().out
    with open(path, "rb") as fh:
        assert make_reader(fh).get_summary().statistics.message_count == len(records)
