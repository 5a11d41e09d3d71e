"""The live session's own files in the run directory: kicks.csv, rewards.csv, phases.csv and report.md's live part.

    kicks.csv    onset_s,detected_s,peak_s,amplitude_m,speed_mps,phase   (times on the source's capture clock)
    rewards.csv  kick_detected_s,t_start,height_m,asked_m,outcome,phase,sent_monotonic_s
    phases.csv   name,rule,start,end,duration_s,kicks,kicks_per_min,amplitude_m   (session s)

The learning curve of the mobile paradigm is the kick rate per minute per
phase; report.md gets it as a table and ``plots/kick_rate.png``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hil.rundir.directory import REPORT_MD, write_atomic

KICKS_CSV = "kicks.csv"
REWARDS_CSV = "rewards.csv"
PHASES_CSV = "phases.csv"
KICK_RATE_PNG = "kick_rate.png"


def phase_rates(session: Any) -> list[dict[str, Any]]:
    """Return one row per phase that ran: its span, kicks and kicks per minute."""
    rows = []
    for ph in session.phase_log:
        n = sum(1 for name in session.kick_phase if name == ph.name)
        dur = ph.end - ph.start
        rows.append({"name": ph.name, "rule": ph.rule, "start": round(ph.start, 3), "end": round(ph.end, 3),
                     "duration_s": round(dur, 3), "kicks": n,
                     "kicks_per_min": round(60.0 * n / dur, 2) if dur > 0 else None,
                     "amplitude_m": round(ph.amplitude_m, 4)})
    return rows


def write_live_files(out: Path, session: Any) -> list[dict[str, Any]]:
    """Write kicks.csv, rewards.csv and phases.csv; return the phase rows."""
    with open(out / KICKS_CSV, "w", encoding="utf-8") as fh:
        fh.write("onset_s,detected_s,peak_s,amplitude_m,speed_mps,phase\n")
        for k, phase in zip(session.detector.kicks, session.kick_phase, strict=False):
            fh.write(f"{k.onset_s:.6f},{k.detected_s:.6f},{k.peak_s:.6f},{k.amplitude_m:.5f},{k.speed:.4f},{phase}\n")
    with open(out / REWARDS_CSV, "w", encoding="utf-8") as fh:
        fh.write("kick_detected_s,t_start,height_m,asked_m,outcome,phase,sent_monotonic_s\n")
        for r, phase, sent in session.rewards:
            fh.write(f"{r.kick_detected_s:.6f},{r.t_start:.6f},{r.height_m:.4f},{r.asked_m:.4f},{r.outcome},{phase},"
                     f"{sent:.6f}\n")
    rows = phase_rates(session)
    cols = ("name", "rule", "start", "end", "duration_s", "kicks", "kicks_per_min", "amplitude_m")
    with open(out / PHASES_CSV, "w", encoding="utf-8") as fh:
        fh.write(",".join(cols) + "\n")
        for row in rows:
            fh.write(",".join("" if row[c] is None else str(row[c]) for c in cols) + "\n")
    return rows


def _plot(out: Path, rows: list[dict[str, Any]]) -> None:
    """Draw the kick rate per phase (the learning curve) into plots/kick_rate.png."""
    import matplotlib  # heavy: only when a report is written

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.2))
    names = [r["name"] for r in rows]
    rates = [r["kicks_per_min"] or 0.0 for r in rows]
    ax.bar(names, rates, color=["#999999" if r["rule"] != "reward" else "#2a7ab0" for r in rows])
    ax.set_ylabel("kicks per minute")
    ax.set_title("kick rate per phase (blue: rewarded)")
    fig.tight_layout()
    (out / "plots").mkdir(exist_ok=True)
    fig.savefig(out / "plots" / KICK_RATE_PNG, dpi=110)
    plt.close(fig)


def append_report(out: Path, session: Any, rows: list[dict[str, Any]], latency: dict[str, Any]) -> None:
    """Add the live section (learning curve, rewards, latency) to report.md."""
    lines = ["", "## Live session", "", "| phase | rule | duration [s] | kicks | kicks/min | amplitude [mm] |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        rate = "n/a" if r["kicks_per_min"] is None else f"{r['kicks_per_min']:.1f}"
        lines.append(f"| {r['name']} | {r['rule']} | {r['duration_s']:.1f} | {r['kicks']} | {rate} | "
                     f"{r['amplitude_m'] * 1000:.1f} |")
    flown = sum(1 for r, _, _ in session.rewards if r.height_m > 0)
    lines += ["", f"Rewards: {flown} bobs flown for {len(session.rewards)} kicks seen by the reward rule.", ""]
    lat = latency.get("pose_to_setpoint_us")
    if lat:
        lines.append(f"Pose received -> setpoint sent: p50 {lat['p50'] / 1000:.2f} ms, p99 {lat['p99'] / 1000:.2f} ms, "
                     f"max {lat['max'] / 1000:.2f} ms over {latency['samples']} samples (latency.csv).")
        cpu, runq = latency.get("on_cpu_us"), latency.get("run_queue_us")
        if cpu and runq:
            lines.append(f"Of that, waiting for a CPU (the kernel's run queue): p99 {runq['p99'] / 1000:.2f} ms; "
                         f"the rest, on a CPU: p50 {cpu['p50'] / 1000:.2f} ms, p99 {cpu['p99'] / 1000:.2f} ms.")
    if rows:
        _plot(out, rows)
        lines += ["", f"![kick rate](plots/{KICK_RATE_PNG})"]
    path = out / REPORT_MD
    text = path.read_text(encoding="utf-8") if path.exists() else ""
    write_atomic(path, text + "\n".join(lines) + "\n")
