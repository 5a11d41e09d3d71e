"""The campaign's summary figure: every trial x controller at a glance (the paper's tables, drawn).

``summary.png`` of a campaign directory, from its summary.csv: four panels
(MSE x, MSE z, DTW x, DTW z), trials along the horizontal axis, one bar per
controller, in the tables' units (MSE in 1e-3 m^2, DTW in m), each bar
labelled with its value. A failed run is a hatched grey stub marked
"failed" (never a zero bar), so a missing number cannot pass for a perfect one.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from hil.rundir.plots import _pyplot, _save

METRICS = (("mse_x", "MSE x [1e-3 m$^2$]", 1e3), ("mse_z", "MSE z [1e-3 m$^2$]", 1e3),
           ("dtw_x", "DTW x [m]", 1.0), ("dtw_z", "DTW z [m]", 1.0))
COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")


def _read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _value(row: dict[str, str] | None, key: str, scale: float) -> float | None:
    if row is None or row.get("status") != "ok" or not row.get(key):
        return None
    v = float(row[key]) * scale
    return v if math.isfinite(v) else None


def plot_summary(summary_csv: str | Path, path: str | Path) -> Path:
    """Write the summary figure of ``summary_csv`` to ``path``; return ``path``."""
    rows = _read(Path(summary_csv))
    trials = list(dict.fromkeys(r["trajectory"] for r in rows))
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    mode = rows[0]["mode"] if rows else "?"
    by = {(r["trajectory"], r["controller"]): r for r in rows}
    plt = _pyplot()
    from matplotlib.patches import Patch  # lazy: matplotlib (~2.6 s to import), only when this runs

    fig, axs = plt.subplots(len(METRICS), 1, figsize=(max(8.0, 1.1 * len(trials) * max(1, len(ctrls)) + 2), 9.5),
                            sharex=True)
    fig.subplots_adjust(left=0.08, right=0.99, top=0.9, bottom=0.07, hspace=0.35)
    x = np.arange(len(trials))
    width = 0.8 / max(1, len(ctrls))
    for ax, (key, label, scale) in zip(axs, METRICS, strict=True):
        top = 0.0
        for c, ctrl in enumerate(ctrls):
            xs = x - 0.4 + width * (c + 0.5)
            for xi, trial in zip(xs, trials, strict=True):
                v = _value(by.get((trial, ctrl)), key, scale)
                if v is None:
                    ax.bar(xi, 0.0, width * 0.9, color="0.85", hatch="//", edgecolor="0.5")
                    ax.text(xi, 0, "failed", rotation=90, ha="center", va="bottom", fontsize=7, color="0.3")
                    continue
                ax.bar(xi, v, width * 0.9, color=COLORS[c % len(COLORS)])
                ax.text(xi, v, f"{v:.3g}", ha="center", va="bottom", fontsize=7)
                top = max(top, v)
        ax.set_ylim(0, top * 1.2 if top > 0 else 1.0)
        ax.set_ylabel(label)
        ax.grid(True, axis="y", lw=0.3, alpha=0.6)
    axs[-1].set_xticks(x, trials)
    axs[-1].set_xlabel("trial")
    handles = [Patch(color=COLORS[c % len(COLORS)], label=ctrl) for c, ctrl in enumerate(ctrls)]
    if any(r.get("status") != "ok" for r in rows):
        handles.append(Patch(facecolor="0.85", hatch="//", edgecolor="0.5", label="failed run"))
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.955), ncol=len(handles), fontsize=9,
               frameon=False)
    fig.suptitle(f"campaign ({mode}): tracking per trial and controller (lower is better)", fontsize=11)
    out = Path(path)
    _save(fig, out)
    plt.close(fig)
    return out
