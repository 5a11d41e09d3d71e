"""A session's figure: every vehicle of `hil fly --session` at a glance (``session.png`` of OUT).

From each vehicle's flight.csv (OUT/NAME/flight.csv, t from the common start): the lab from above (x, y:
placed reference dashed, measured solid, a vehicle per colour), x and z against time, and the distance
between every pair of measured positions against time with the session's ``min_m``.
"""

from __future__ import annotations

import csv
import itertools
from pathlib import Path

import numpy as np

from hil.rundir.plots import _pyplot, _save

SESSION_PNG = "session.png"
COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray",
          "tab:olive", "tab:cyan")


def _flight(path: Path) -> np.ndarray | None:
    """Return flight.csv as (N, 7) t, ref_x, ref_y, ref_z, x, y, z, or None when missing or empty."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = [[float(v) for v in r] for r in list(csv.reader(fh))[1:] if r]
    except (OSError, ValueError):
        return None
    return np.asarray(rows) if rows else None


def write_session_plot(out: Path, names: list[str], min_m: float, title: str) -> Path | None:
    """Draw OUT/session.png from every vehicle's flight.csv; return its path (None: no vehicle flew)."""
    flights = {n: f for n in names if (f := _flight(out / n / "flight.csv")) is not None}
    if not flights:
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    top, xt, zt, sep = axes[0, 0], axes[0, 1], axes[1, 1], axes[1, 0]
    for k, (name, f) in enumerate(flights.items()):
        c = COLORS[k % len(COLORS)]
        top.plot(f[:, 1], f[:, 2], ls="--", color=c, lw=0.8)
        top.plot(f[:, 4], f[:, 5], color=c, lw=1.2, label=name)
        for ax, i in ((xt, 1), (zt, 3)):
            ax.plot(f[:, 0], f[:, i], ls="--", color=c, lw=0.8)
            ax.plot(f[:, 0], f[:, i + 3], color=c, lw=1.2)
    for a, b in itertools.combinations(flights, 2):
        fa, fb = flights[a], flights[b]
        t = fa[:, 0] if fa[-1, 0] >= fb[-1, 0] else fb[:, 0]
        d = np.linalg.norm(np.stack([np.interp(t, fa[:, 0], fa[:, 4 + i]) - np.interp(t, fb[:, 0], fb[:, 4 + i])
                                     for i in range(3)], axis=1), axis=1)
        sep.plot(t, d, lw=1.2, label=f"{a} / {b}")
    sep.axhline(min_m, color="firebrick", ls="--", lw=1.0, label=f"min_m {min_m:g} m")
    top.set(title="lab from above (reference dashed)", xlabel="x [m]", ylabel="y [m]")
    top.set_aspect("equal", adjustable="datalim")
    xt.set(title="x", xlabel="t from the common start [s]", ylabel="x [m]")
    zt.set(title="z", xlabel="t from the common start [s]", ylabel="z [m]")
    sep.set(title="separation (measured)", xlabel="t from the common start [s]", ylabel="distance [m]")
    sep.set_ylim(bottom=0.0)
    top.legend(fontsize=8)
    sep.legend(fontsize=8)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    path = out / SESSION_PNG
    _save(fig, path)
    plt.close(fig)
    return path
