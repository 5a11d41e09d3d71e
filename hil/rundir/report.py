"""report.md of a run directory: the scores table, the run's facts, and the figures."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from hil.rundir.params import differences


def _num(value: Any, fmt: str) -> str:
    return "n/a" if value is None else format(value, fmt)


def _jitter(j: Mapping[str, Any] | None) -> str:
    if not j or all(j.get(k) is None for k in ("p50", "p99", "max")):
        return "not measured (in-process: each setpoint is applied at its physics tick, no link)"
    return f"p50 {_num(j.get('p50'), '.3f')} ms, p99 {_num(j.get('p99'), '.3f')} ms, max {_num(j.get('max'), '.3f')} ms"


def _failsafe(fs: Any) -> str:
    if not fs:
        return "none"
    if isinstance(fs, Mapping):
        return " -> ".join(str(fs[k]) for k in ("cause", "action") if fs.get(k) is not None) or str(dict(fs))
    return str(fs)


def _empty(v: Any) -> bool:
    return v is None or (isinstance(v, (list, tuple, Mapping)) and len(v) == 0)


def _value(v: Any) -> str:
    if isinstance(v, Mapping):
        return "; ".join(f"{k} {_value(x)}" for k, x in v.items() if not _empty(x))
    if isinstance(v, (list, tuple)):
        return ", ".join(_value(x) for x in v)
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _items(key: str, v: Any) -> list[str]:
    """Return markdown list lines for one extra metrics entry; a mapping becomes a nested list."""
    if not isinstance(v, Mapping):
        return [f"- {key}: {_value(v)}"]
    return [f"- {key}:"] + [f"  - {k}: {_value(x)}" for k, x in v.items() if not _empty(x)]


def params_lines(params: Mapping[str, Any] | None) -> list[str]:
    """Return report.md's parameter section: where params.json came from and what differs from the defaults."""
    if not params:
        return []
    diff = differences(params)
    n = len(params.get("params") or {})
    lines = ["", "## Parameters", "",
             f"{n} parameters in force "
             f"({params.get('source')}{'' if params.get('complete', True) else ', INCOMPLETE'}); "
             + (f"{len(diff)} differ from the defaults:" if diff else "all at their defaults."), ""]
    if diff:
        lines += ["| parameter | value | default |", "|---|---:|---:|"]
        lines += [f"| {name} | {value:.6g} | {default:.6g} |" for name, value, default in diff]
    return lines


def render_markdown(metrics: Mapping[str, Any], plots: Sequence[Path], extra_files: Sequence[str] = (),
                    no_plots: str = "Too few samples for figures.", params: Mapping[str, Any] | None = None) -> str:
    """Return the text of report.md for ``metrics`` (metrics.json layout) and the written ``plots``."""
    mse, dtw, lag = metrics.get("mse") or {}, metrics.get("dtw") or {}, metrics.get("lag_s") or {}
    safety = metrics.get("safety") or {}

    axes = ("x", "y", "z") if "y" in mse else ("x", "z")  # y: a 3D run (docs/CONTRACT.md)

    def row(label: str, values: Mapping[str, Any], scale: float, fmt: str) -> str:
        cells = [_num(None if values.get(a) is None else values[a] * scale, fmt) for a in axes]
        return f"| {label} | " + " | ".join(cells) + " |"

    fly = metrics.get("fly") or {}
    if fly.get("result") == "not started":
        return "\n".join([
            f"# {metrics.get('trajectory')} - {metrics.get('controller')} ({metrics.get('mode')}): not started", "",
            f"The flight did not start (nothing was armed, nothing to score): {fly.get('reason')}", "",
            f"- vehicle: {metrics.get('vehicle')}; last phase: {fly.get('phase')}", "",
            "Files: " + ", ".join(f"[{f}]({f})" for f in ["metrics.json", *extra_files]), ""])
    lines = [
        f"# {metrics.get('trajectory')} - {metrics.get('controller')} ({metrics.get('mode')})",
        "",
        "Tracking of the placed ankle trajectory, scored as in the paper: mean squared error",
        "(one-to-one) and the Dynamic Time Warping minimum-path distance (local cost |a_i - b_j|).",
        "",
        "| | " + " | ".join(axes) + " |",
        "|---|" + "---:|" * len(axes),
        row("MSE [1e-3 m^2]", mse, 1e3, ".3f"),
        row("DTW [m]", dtw, 1.0, ".3f"),
        row("lag [s] (+ = response late)", lag, 1.0, ".3f"),
        "",
        f"- vehicle: {metrics.get('vehicle')}",
        f"- samples: {metrics.get('samples')} over {_num(metrics.get('duration_s'), '.2f')} s, "
        f"setpoint rate {_num(metrics.get('setpoint_rate_hz'), '.2f')} Hz",
        f"- send jitter: {_jitter(metrics.get('send_jitter_ms'))}",
        f"- safety: {safety.get('clamped', 0)} setpoints clamped, {safety.get('breaches', 0)} breaches, "
        f"failsafe: {_failsafe(safety.get('failsafe'))}",
    ]
    known = {"trajectory", "controller", "mode", "vehicle", "mse", "dtw", "samples", "duration_s", "lag_s",
             "setpoint_rate_hz", "send_jitter_ms", "safety"}
    for key in sorted(k for k in metrics if k not in known and not _empty(metrics[k])):
        lines += _items(key, metrics[key])
    lines += params_lines(params)
    if plots:
        lines += ["", "## Figures", ""]
        titles = {
            "tracking.png": "Reference and response per axis (paper Fig. 3)",
            "dtw_alignment.png": "DTW alignment (paper Figs. 5-6)",
            "dtw_cost.png": "DTW cost matrix and minimum path (paper Figs. 7-8)",
        }
        for p in plots:
            lines += [f"### {titles.get(p.name, p.stem)}", "", f"![{p.stem}](plots/{p.name})", ""]
    else:
        lines += ["", no_plots]
    files = ["flight.csv", "metrics.json", *extra_files]
    lines += ["", "Files: " + ", ".join(f"[{f}]({f})" for f in files), ""]
    return "\n".join(lines)
