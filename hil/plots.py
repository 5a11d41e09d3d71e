"""The paper's figures for one run, as PNG files (matplotlib, Agg backend).

- ``tracking.png``: reference and response per axis over time (paper Fig. 3).
- ``dtw_alignment.png``: DTW element correspondences drawn as lines between
  the reference and the (offset) response (paper Figs. 5-6).
- ``dtw_cost.png``: the accumulated DTW cost matrix with its minimum path
  (paper Figs. 7-8); a good alignment stays near the diagonal.

DTW pictures are drawn from decimated series (``hil.dtw.cost_matrix``) so
memory and time stay bounded on long trials; the titles carry the
full-resolution scores from metrics.json.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from hil import dtw
from hil.metrics import AXES, Flight

PLOT_FILES = ("tracking.png", "dtw_alignment.png", "dtw_cost.png")
_DPI = 100
_REF_COLOR = "0.15"
_RESP_COLOR = "tab:blue"
_ALIGN_MAX = 500  # samples per series for the alignment picture
_ALIGN_LINES = 160  # correspondence lines drawn at most (denser is a grey smear)
_COST_MAX = 300  # samples per side of the cost-matrix picture


@dataclass(frozen=True)
class PlotLabels:
    """What a figure title says about the run."""

    trajectory: str
    controller: str
    mode: str  # "position" | "feedforward"
    mse: Mapping[str, float | None]  # m^2 per axis
    dtw: Mapping[str, float | None]  # m per axis
    lag: Mapping[str, float | None] = field(default_factory=dict)  # s per axis (+ = response late)
    feasible: Any = None  # (n, 3) m: the feasible reference the vehicle was asked to fly (feasible.csv), or None
    switches: tuple[tuple[float, str], ...] = ()  # (replay s, "pid -> mellinger") of `fly --lag-switch`

    def headline(self) -> str:
        """Return the one-line title prefix: trial, controller, mode."""
        return f"{self.trajectory} - {self.controller} ({self.mode})"

    def axis_scores(self, axis: str) -> str:
        """Return "MSE ... DTW ..." for ``axis`` in the paper's units."""
        m, d = self.mse.get(axis), self.dtw.get(axis)
        ms = "n/a" if m is None else f"{m * 1e3:.3f}e-3 m$^2$"
        ds = "n/a" if d is None else f"{d:.3f} m"
        lag = self.lag.get(axis)
        return f"MSE {ms}, DTW {ds}" + ("" if lag is None else f", lag {lag:+.3f} s")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    # Atomic: a reader (or a crash) never sees half a PNG.
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, dpi=_DPI, format="png", pil_kwargs={"compress_level": 1})
    os.replace(tmp, path)


def plot_tracking(flight: Flight, labels: PlotLabels, path: Path) -> None:
    """Write reference vs response per axis over time (paper Fig. 3) to ``path``."""
    plt = _pyplot()
    fig, axs = plt.subplots(len(AXES), 1, figsize=(9, 5.2), sharex=True)
    fig.subplots_adjust(left=0.09, right=0.98, top=0.9, bottom=0.1, hspace=0.25)
    for ax, name in zip(axs, AXES):
        ref, meas = flight.axis(name)
        ax.plot(flight.t, ref, color=_REF_COLOR, lw=1.1, label="reference (ankle, placed)")
        fe = labels.feasible
        if fe is not None and len(fe) == flight.n:
            ax.plot(flight.t, fe[:, "xyz".index(name)], color="tab:orange", lw=1.0, ls="--",
                    label="feasible reference (asked)")
        ax.plot(flight.t, meas, color=_RESP_COLOR, lw=1.1, label=f"response ({labels.controller})")
        for ts, what in labels.switches:
            ax.axvline(ts, color="tab:red", lw=0.9, ls=":")
            ax.annotate(what, (ts, 1.0), xycoords=("data", "axes fraction"), fontsize=7, color="tab:red",
                        va="top", ha="left")
        ax.set_ylabel(f"{name} [m]")
        ax.set_title(f"{name}: {labels.axis_scores(name)}", fontsize=9, loc="left", y=1.0)
        ax.grid(True, lw=0.3, alpha=0.6)
    axs[0].legend(loc="upper right", fontsize=8, framealpha=0.85)
    axs[-1].set_xlabel("time [s]")
    fig.suptitle(f"{labels.headline()}: tracking", fontsize=11)
    _save(fig, path)
    plt.close(fig)


def plot_alignment(flight: Flight, labels: PlotLabels, path: Path) -> None:
    """Write DTW correspondences between reference and response per axis (paper Figs. 5-6) to ``path``."""
    plt = _pyplot()
    from matplotlib.collections import LineCollection

    fig, axs = plt.subplots(len(AXES), 1, figsize=(9, 5.8), sharex=True)
    fig.subplots_adjust(left=0.07, right=0.98, top=0.9, bottom=0.09, hspace=0.22)
    stride = max(1, int(np.ceil(flight.n / _ALIGN_MAX)))
    idx = np.arange(0, flight.n, stride)
    t = flight.t[idx]
    for ax, name in zip(axs, AXES):
        ref_full, meas_full = flight.axis(name)
        ref, meas = ref_full[idx], meas_full[idx]
        # Centre both series and drop the response below the reference so
        # the correspondences read as lines between two traces.
        span = max(float(np.ptp(ref)), float(np.ptp(meas)), 1e-6)
        top = ref - np.mean(ref)
        bottom = meas - np.mean(meas) - 1.4 * span
        path_ij = dtw.dtw_path(ref, meas)
        step = max(1, int(np.ceil(path_ij.shape[0] / _ALIGN_LINES)))
        pairs = path_ij[::step]
        segs = np.stack(
            [np.column_stack([t[pairs[:, 0]], top[pairs[:, 0]]]), np.column_stack([t[pairs[:, 1]], bottom[pairs[:, 1]]])],
            axis=1,
        )
        ax.add_collection(LineCollection(segs, colors="tab:orange", linewidths=0.5, alpha=0.55))
        ax.plot(t, top, color=_REF_COLOR, lw=1.1, label="reference")
        ax.plot(t, bottom, color=_RESP_COLOR, lw=1.1, label="response (offset)")
        ax.set_yticks([])
        ax.set_ylabel(f"{name}, traces offset (span {span * 1e3:.0f} mm)")
        ax.set_title(f"{name}: {labels.axis_scores(name)}", fontsize=9, loc="left", y=1.0)
        ax.grid(True, axis="x", lw=0.3, alpha=0.6)
    axs[0].legend(loc="upper right", fontsize=8, framealpha=0.85)
    axs[-1].set_xlabel("time [s]")
    note = f", every {stride}th sample" if stride > 1 else ""
    fig.suptitle(f"{labels.headline()}: DTW alignment{note}", fontsize=11)
    _save(fig, path)
    plt.close(fig)


def plot_cost(flight: Flight, labels: PlotLabels, path: Path) -> None:
    """Write the accumulated DTW cost matrix with its minimum path per axis (paper Figs. 7-8) to ``path``."""
    plt = _pyplot()
    fig, axs = plt.subplots(1, len(AXES), figsize=(10.5, 4.8))
    fig.subplots_adjust(left=0.06, right=0.93, top=0.86, bottom=0.11, wspace=0.38)
    for ax, name in zip(axs, AXES):
        ref, meas = flight.axis(name)
        cm = dtw.cost_matrix(ref, meas, max_len=_COST_MAX)
        ta, tb = flight.t[cm.ia], flight.t[cm.ib]
        extent = (tb[0], tb[-1], ta[-1], ta[0])  # rows = reference time downwards, as a matrix
        im = ax.imshow(cm.acc, origin="upper", extent=extent, aspect="auto", cmap="viridis", interpolation="nearest")
        ax.plot([tb[0], tb[-1]], [ta[0], ta[-1]], color="white", lw=0.8, ls=":", label="diagonal")
        ax.plot(tb[cm.path[:, 1]], ta[cm.path[:, 0]], color="tab:red", lw=1.3, label="minimum path")
        ax.set_xlabel("response time [s]")
        ax.set_ylabel("reference time [s]")
        ax.set_title(f"{name}: {labels.axis_scores(name)}", fontsize=9, y=1.0)
        # Decimated series accumulate fewer cells than the full-resolution DTW of the title.
        what = "accumulated cost [m]" if cm.stride == 1 else f"accumulated cost, every {cm.stride}th sample [m]"
        fig.colorbar(im, ax=ax, label=what, fraction=0.05, pad=0.03)
    axs[0].legend(loc="lower left", fontsize=8, framealpha=0.85)
    fig.suptitle(f"{labels.headline()}: DTW cost matrix and minimum path", fontsize=11)
    _save(fig, path)
    plt.close(fig)


def plot_comparison(trajectory: str, mode: str, flights: Mapping[str, Flight], mse: Mapping[str, Mapping[str, float]],
                    path: Path) -> None:
    """Write the reference and every controller's response per axis for one trial (paper Fig. 3) to ``path``.

    ``flights`` maps controller -> Flight of the same trajectory (the reference
    is taken from the first); ``mse`` maps controller -> {"x": m^2, "z": m^2}.
    """
    plt = _pyplot()
    fig, axs = plt.subplots(len(AXES), 1, figsize=(9, 5.2), sharex=True)
    fig.subplots_adjust(left=0.09, right=0.98, top=0.9, bottom=0.1, hspace=0.25)
    first = next(iter(flights.values()))
    colors = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")
    for ax, name in zip(axs, AXES):
        ref, _ = first.axis(name)
        ax.plot(first.t, ref, color=_REF_COLOR, lw=1.3, label="reference (ankle, placed)")
        for color, (ctrl, fl) in zip(colors, flights.items()):
            m = mse.get(ctrl, {}).get(name)
            tag = "" if m is None else f" (MSE {m * 1e3:.3f}e-3 m$^2$)"
            ax.plot(fl.t, fl.axis(name)[1], color=color, lw=1.0, label=f"{ctrl}{tag}")
        ax.set_ylabel(f"{name} [m]")
        ax.grid(True, lw=0.3, alpha=0.6)
        ax.legend(loc="upper right", fontsize=7, framealpha=0.85)
    axs[-1].set_xlabel("time [s]")
    fig.suptitle(f"{trajectory} ({mode}): reference and responses", fontsize=11)
    _save(fig, path)
    plt.close(fig)


def write_plots(flight: Flight, labels: PlotLabels, plots_dir: Path) -> list[Path]:
    """Write every figure of ``PLOT_FILES`` into ``plots_dir`` and return their paths (none for < 2 samples)."""
    plots_dir.mkdir(parents=True, exist_ok=True)
    if flight.n < 2:
        return []
    out = []
    for name, fn in zip(PLOT_FILES, (plot_tracking, plot_alignment, plot_cost)):
        fn(flight, labels, plots_dir / name)
        out.append(plots_dir / name)
    return out
