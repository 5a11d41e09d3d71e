"""The paper's figures for one run, as PNG files (matplotlib, Agg backend).

- ``tracking.png``: reference and response per axis over time (paper Fig. 3),
  beside the lab seen from the side (x-z) with the fence, its margin and
  the floor, to scale.
- ``dtw_alignment.png``: DTW element correspondences drawn as lines between
  the reference and the (offset) response (paper Figs. 5-6).
- ``dtw_cost.png``: the accumulated DTW cost matrix with its minimum path
  (paper Figs. 7-8); a good alignment stays near the diagonal. The colour
  bar is the paper's D in metres; its marked value is D at the path's end,
  the DTW distance of the panel title.

Every panel names its axis' MSE, DTW and lag; legends sit above the data;
an aborted run says so in its title and marks where the record ends. The
campaign's summary figure is ``hil.rundir.summary_plot``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from hil.scoring import dtw
from hil.scoring.metrics import AXES, Flight, scored_axes

PLOT_FILES = ("tracking.png", "dtw_alignment.png", "dtw_cost.png")
_DPI = 100
_REF_COLOR = "0.15"
_FEASIBLE_COLOR = "tab:orange"
_RESP_COLOR = "tab:blue"
_FENCE_COLOR = "tab:red"
_FLOOR_COLOR = "saddlebrown"
_ALIGN_MAX = 1000  # samples per series for the alignment picture
_ALIGN_LINES = 160  # correspondence lines drawn at most (denser is a grey smear)
_COST_MAX = 1000  # samples per side of the cost matrix at full resolution (8 MB); longer series are decimated
_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class FenceBox:
    """The lab's fence (safety.profile.Fence), m, lab frame z up."""

    min: tuple[float, float, float]
    max: tuple[float, float, float]
    margin: float

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> "FenceBox | None":
        """Return the box of a metrics.json ``fence`` entry, or None."""
        if not d:
            return None
        return cls(tuple(map(float, d["min"])), tuple(map(float, d["max"])), float(d["margin"]))  # type: ignore[arg-type]


@dataclass(frozen=True)
class PlotLabels:
    """What a figure says about the run."""

    trajectory: str
    controller: str
    mode: str  # "position" | "feedforward"
    mse: Mapping[str, float | None]  # m^2 per axis
    dtw: Mapping[str, float | None]  # m per axis
    lag_s: Mapping[str, float | None] | None = None  # s per axis, + = response late
    fence: FenceBox | None = None
    aborted: str | None = None  # why the run stopped early, None when it completed
    # (n, 3) m: the feasible reference the vehicle was asked to fly (feasible.csv), or None
    feasible: np.ndarray | None = None
    switches: tuple[tuple[float, str], ...] = ()  # (replay s, "pid -> mellinger") of `fly --lag-switch`

    def headline(self) -> str:
        """Return the one-line title prefix: trial, controller, mode (and ABORTED)."""
        head = f"{self.trajectory} - {self.controller} ({self.mode})"
        return head + (" - ABORTED" if self.aborted else "")

    def axis_scores(self, axis: str) -> str:
        """Return "MSE ..., DTW ..., lag ..." for ``axis`` in the paper's units."""
        m, d = self.mse.get(axis), self.dtw.get(axis)
        lag = (self.lag_s or {}).get(axis)
        ms = "n/a" if m is None else f"{m * 1e3:.3f}e-3 m$^2$"
        ds = "n/a" if d is None else f"{d:.3f} m"
        ls = "n/a" if lag is None else f"{lag:+.3f} s"
        return f"MSE {ms}, DTW {ds}, lag {ls}"


def _pyplot():
    import matplotlib  # lazy: matplotlib (~2.6 s to import), only when this runs

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt  # lazy: matplotlib (~2.6 s to import), only when this runs

    return plt


def _save(fig, path: Path) -> None:
    # Atomic: a reader (or a crash) never sees half a PNG.
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, dpi=_DPI, format="png", pil_kwargs={"compress_level": 1})
    os.replace(tmp, path)


def _title(fig, labels: PlotLabels, what: str) -> None:
    fig.suptitle(f"{labels.headline()}: {what}", fontsize=11, color="firebrick" if labels.aborted else "black")
    if labels.aborted:
        fig.text(0.5, 0.935, f"run aborted: {labels.aborted}"[:150], ha="center", fontsize=8, color="firebrick")


def _legend_above(fig, handles: list, top: float) -> None:
    """Put one legend for the whole figure between the title and the panels (never on the data)."""
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, top), ncol=len(handles), fontsize=8,
               frameon=False)


def _mark_end(ax, flight: Flight, labels: PlotLabels) -> None:
    if labels.aborted and flight.n:
        ax.axvline(flight.t[-1], color="firebrick", lw=1.0, ls="--")


def _fence_lines(ax, labels: PlotLabels, axis: str, values: np.ndarray) -> None:
    """Draw the fence faces (and the floor on z) when near the data; say where they are when off-scale."""
    fence = labels.fence
    lo, hi = float(np.min(values)), float(np.max(values))
    pad = max(0.15 * (hi - lo), 0.005)
    ax.set_ylim(lo - pad, hi + pad)
    if fence is None:
        return
    k = _AXIS_INDEX[axis]
    faces = [("fence", fence.min[k], _FENCE_COLOR), ("fence", fence.max[k], _FENCE_COLOR)]
    if axis == "z":
        faces.append(("floor", 0.0, _FLOOR_COLOR))
    off = []
    for name, v, color in faces:
        if lo - pad <= v <= hi + pad:
            ax.axhline(v, color=color, lw=1.2, ls="--")
        else:
            off.append(f"{name} at {v:.2f} m ({'below' if v < lo else 'above'})")
    if off:
        ax.text(0.995, 0.03, "off scale: " + ", ".join(off), transform=ax.transAxes, ha="right", va="bottom",
                fontsize=7, color=_FENCE_COLOR)


def _fence_box(ax, f, a: int, b: int) -> None:
    """Draw the fence and its margin in the plane of lab axes ``a`` (across) and ``b`` (up the page); x limits."""
    from matplotlib.patches import Rectangle  # lazy: matplotlib (~2.6 s to import), only when this runs

    ax.add_patch(Rectangle((f.min[a], f.min[b]), f.max[a] - f.min[a], f.max[b] - f.min[b], fill=False,
                           ec=_FENCE_COLOR, lw=1.4))
    m = f.margin
    ax.add_patch(Rectangle((f.min[a] + m, f.min[b] + m), f.max[a] - f.min[a] - 2 * m, f.max[b] - f.min[b] - 2 * m,
                           fill=False, ec=_FENCE_COLOR, lw=0.8, ls=":"))
    ax.set_xlim(f.min[a] - 0.2, f.max[a] + 0.2)


def _lab_side(ax, flight: Flight, labels: PlotLabels) -> None:
    """The lab from the side (x-z, to scale): fence, margin, floor, the reference and the response."""
    _lab_view(ax, flight, labels, 2, "lab, side view")


def _lab_top(ax, flight: Flight, labels: PlotLabels) -> None:
    """The lab from above (x-y, to scale; a 3D run): fence, margin, the reference and the response."""
    _lab_view(ax, flight, labels, 1, "lab, from above")


def _lab_view(ax, flight: Flight, labels: PlotLabels, b: int, title: str) -> None:
    """The lab in the plane of x and lab axis ``b`` (2: z, with the floor; 1: y), to scale."""
    f = labels.fence
    if f is not None:
        _fence_box(ax, f, 0, b)
        ax.set_ylim(-0.1 if b == 2 else f.min[b] - 0.2, f.max[b] + 0.2)
    if b == 2:
        ax.axhline(0.0, color=_FLOOR_COLOR, lw=2.0)
    ax.plot(flight.ref[:, 0], flight.ref[:, b], color=_REF_COLOR, lw=0.9)
    ax.plot(flight.meas[:, 0], flight.meas[:, b], color=_RESP_COLOR, lw=0.9)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel(f"{'xyz'[b]} [m]")
    ax.set_title(title, fontsize=9)
    ax.grid(True, lw=0.3, alpha=0.6)


def plot_tracking(flight: Flight, labels: PlotLabels, path: Path) -> None:
    """Write reference vs response per axis over time (paper Fig. 3) beside the lab's side view to ``path``."""
    plt = _pyplot()
    from matplotlib.lines import Line2D  # lazy: matplotlib (~2.6 s to import), only when this runs

    axes = scored_axes(flight.ref)  # a y panel for a 3D run
    fig = plt.figure(figsize=(12, 5.6 if len(axes) == 2 else 7.6))
    gs = fig.add_gridspec(len(axes), 2, width_ratios=(3.0, 1.25), left=0.07, right=0.98, top=0.82, bottom=0.1,
                          hspace=0.38, wspace=0.18)
    axs = [fig.add_subplot(gs[i, 0]) for i in range(len(axes))]
    for ax, name in zip(axs, axes, strict=True):
        ref, meas = flight.axis(name)
        ax.plot(flight.t, ref, color=_REF_COLOR, lw=1.1)
        fe = labels.feasible
        if fe is not None and len(fe) == flight.n:
            ax.plot(flight.t, fe[:, "xyz".index(name)], color=_FEASIBLE_COLOR, lw=1.0, ls="--")
        ax.plot(flight.t, meas, color=_RESP_COLOR, lw=1.1)
        for ts, what in labels.switches:
            ax.axvline(ts, color="tab:red", lw=0.9, ls=":")
            ax.annotate(what, (ts, 1.0), xycoords=("data", "axes fraction"), fontsize=7, color="tab:red",
                        va="top", ha="left")
        _fence_lines(ax, labels, name, np.concatenate([ref, meas]))
        _mark_end(ax, flight, labels)
        ax.set_ylabel(f"{name} [m]")
        ax.set_title(f"{name}: {labels.axis_scores(name)}", fontsize=9, loc="left")
        ax.grid(True, lw=0.3, alpha=0.6)
    for other in axs[:-1]:
        other.sharex(axs[-1])
    axs[-1].set_xlabel("time [s]")
    if len(axes) == 2:
        _lab_side(fig.add_subplot(gs[:, 1]), flight, labels)
    else:  # a 3D run: the lab from the side and from above
        _lab_side(fig.add_subplot(gs[:2, 1]), flight, labels)
        _lab_top(fig.add_subplot(gs[2, 1]), flight, labels)
    handles = [Line2D([], [], color=_REF_COLOR, label="reference (ankle, placed)"),
               Line2D([], [], color=_RESP_COLOR, label=f"response ({labels.controller})"),
               *([Line2D([], [], color=_FEASIBLE_COLOR, ls="--", label="feasible reference (asked)")]
                 if labels.feasible is not None else []),
               *([Line2D([], [], color="tab:red", ls=":", label="controller switch")] if labels.switches else []),
               Line2D([], [], color=_FENCE_COLOR, ls="--", label="fence"),
               Line2D([], [], color=_FENCE_COLOR, ls=":", label="fence - margin"),
               Line2D([], [], color=_FLOOR_COLOR, lw=2, label="floor")]
    if labels.aborted:
        handles.append(Line2D([], [], color="firebrick", ls="--", label="record ends (aborted)"))
    _legend_above(fig, handles, 0.92)
    _title(fig, labels, "tracking")
    _save(fig, path)
    plt.close(fig)


def plot_alignment(flight: Flight, labels: PlotLabels, path: Path) -> None:
    """Write DTW correspondences between reference and response per axis (paper Figs. 5-6) to ``path``."""
    plt = _pyplot()
    from matplotlib.collections import LineCollection  # lazy: matplotlib (~2.6 s to import), only when this runs
    from matplotlib.lines import Line2D  # lazy: matplotlib (~2.6 s to import), only when this runs

    axes = scored_axes(flight.ref)
    fig, axs = plt.subplots(len(axes), 1, figsize=(9, 6.0 if len(axes) == 2 else 8.4), sharex=True)
    fig.subplots_adjust(left=0.07, right=0.98, top=0.84, bottom=0.09, hspace=0.28)
    stride = max(1, int(np.ceil(flight.n / _ALIGN_MAX)))
    idx = np.arange(0, flight.n, stride)
    t = flight.t[idx]
    for ax, name in zip(axs, axes, strict=True):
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
            [np.column_stack([t[pairs[:, 0]], top[pairs[:, 0]]]),
             np.column_stack([t[pairs[:, 1]], bottom[pairs[:, 1]]])],
            axis=1,
        )
        ax.add_collection(LineCollection(list(segs), colors="tab:orange", linewidths=0.5, alpha=0.55))
        ax.plot(t, top, color=_REF_COLOR, lw=1.1)
        ax.plot(t, bottom, color=_RESP_COLOR, lw=1.1)
        _mark_end(ax, flight, labels)
        ax.set_yticks([])
        ax.set_ylabel(f"{name}, traces offset\n(span {span * 1e3:.0f} mm)")
        ax.set_title(f"{name}: {labels.axis_scores(name)}", fontsize=9, loc="left")
        ax.grid(True, axis="x", lw=0.3, alpha=0.6)
    axs[-1].set_xlabel("time [s]")
    drawn = "" if stride == 1 else f" (1 sample in {stride} drawn)"
    handles = [Line2D([], [], color=_REF_COLOR, label="reference"),
               Line2D([], [], color=_RESP_COLOR, label="response (offset below)"),
               Line2D([], [], color="tab:orange", lw=0.8, label=f"DTW correspondences{drawn}")]
    _legend_above(fig, handles, 0.92)
    _title(fig, labels, "DTW alignment")
    _save(fig, path)
    plt.close(fig)


def plot_cost(flight: Flight, labels: PlotLabels, path: Path) -> None:
    """Write the accumulated DTW cost matrix with its minimum path per axis (paper Figs. 7-8) to ``path``."""
    plt = _pyplot()
    from matplotlib.lines import Line2D  # lazy: matplotlib (~2.6 s to import), only when this runs

    axes = scored_axes(flight.ref)
    fig, axs = plt.subplots(1, len(axes), figsize=(11 if len(axes) == 2 else 16, 5.2))
    fig.subplots_adjust(left=0.06, right=0.93, top=0.8, bottom=0.1, wspace=0.42)
    for ax, name in zip(axs, axes, strict=True):
        ref, meas = flight.axis(name)
        cm = dtw.cost_matrix(ref, meas, max_len=_COST_MAX)
        full = labels.dtw.get(name)
        # At full resolution D's end cell is the title's DTW; a decimated matrix sums fewer cells, so it is
        # scaled to end on the full-resolution value, and the colour bar says so.
        scale = full / cm.distance if cm.stride > 1 and full and cm.distance > 0 else 1.0
        acc = cm.acc * scale
        end = float(acc[-1, -1])
        ta, tb = flight.t[cm.ia], flight.t[cm.ib]
        extent = (tb[0], tb[-1], ta[-1], ta[0])  # rows = reference time downwards, as a matrix
        im = ax.imshow(acc, origin="upper", extent=extent, aspect="auto", cmap="viridis", interpolation="nearest")
        ax.plot([tb[0], tb[-1]], [ta[0], ta[-1]], color="white", lw=0.8, ls=":")
        ax.plot(tb[cm.path[:, 1]], ta[cm.path[:, 0]], color="tab:red", lw=1.3)
        ax.scatter([tb[-1]], [ta[-1]], s=30, color="white", edgecolors="tab:red", zorder=5, clip_on=False)
        ax.set_xlabel("response time [s]")
        ax.set_ylabel("reference time [s]")
        ax.set_title(f"{name}: {labels.axis_scores(name)}", fontsize=9)
        what = "accumulated cost D [m]" if cm.stride == 1 else \
            f"accumulated cost D [m] (1 sample in {cm.stride},\nscaled to full resolution)"
        bar = fig.colorbar(im, ax=ax, fraction=0.05, pad=0.03)
        bar.set_label(f"{what}; red: path end = DTW {end:.3f} m", fontsize=8)
        bar.ax.axhline(end, color="tab:red", lw=2.5)
    handles = [Line2D([], [], color="white", ls=":", label="diagonal (no lag)", markeredgecolor="k"),
               Line2D([], [], color="tab:red", label="minimum path"),
               Line2D([], [], marker="o", ls="", color="white", markeredgecolor="tab:red",
                      label="path end: D = DTW distance")]
    leg = fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.92), ncol=3, fontsize=8,
                     frameon=True, facecolor="0.85")
    leg.get_frame().set_linewidth(0)
    _title(fig, labels, "DTW cost matrix and minimum path")
    _save(fig, path)
    plt.close(fig)


def plot_comparison(trajectory: str, mode: str, flights: Mapping[str, Flight], mse: Mapping[str, Mapping[str, float]],
                    path: Path) -> None:
    """Write the reference and every controller's response per axis for one trial (paper Fig. 3) to ``path``.

    ``flights`` maps controller -> Flight of the same trajectory (the reference
    is taken from the first); ``mse`` maps controller -> {"x": m^2, "z": m^2}.
    """
    plt = _pyplot()
    from matplotlib.lines import Line2D  # lazy: matplotlib (~2.6 s to import), only when this runs

    fig, axs = plt.subplots(len(AXES), 1, figsize=(9, 5.6), sharex=True)
    fig.subplots_adjust(left=0.09, right=0.98, top=0.84, bottom=0.1, hspace=0.3)
    first = next(iter(flights.values()))
    colors = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")  # zips below: at most five controllers
    for ax, name in zip(axs, AXES, strict=True):
        ref, _ = first.axis(name)
        ax.plot(first.t, ref, color=_REF_COLOR, lw=1.3)
        tags = []
        for color, (ctrl, fl) in zip(colors, flights.items(), strict=False):
            m = mse.get(ctrl, {}).get(name)
            tags.append(f"{ctrl} {'n/a' if m is None else f'{m * 1e3:.3f}'}")
            ax.plot(fl.t, fl.axis(name)[1], color=color, lw=1.0)
        ax.set_ylabel(f"{name} [m]")
        ax.set_title(f"{name}: MSE [1e-3 m$^2$] " + ", ".join(tags), fontsize=9, loc="left")
        ax.grid(True, lw=0.3, alpha=0.6)
    axs[-1].set_xlabel("time [s]")
    handles = [Line2D([], [], color=_REF_COLOR, lw=1.3, label="reference (ankle, placed)")]
    handles += [Line2D([], [], color=c, label=ctrl) for c, ctrl in zip(colors, flights, strict=False)]
    _legend_above(fig, handles, 0.92)
    fig.suptitle(f"{trajectory} ({mode}): reference and responses", fontsize=11)
    _save(fig, path)
    plt.close(fig)


def write_plots(flight: Flight, labels: PlotLabels, plots_dir: Path) -> list[Path]:
    """Write every figure of ``PLOT_FILES`` into ``plots_dir`` and return their paths (none for < 2 samples)."""
    plots_dir.mkdir(parents=True, exist_ok=True)
    if flight.n < 2:
        return []
    out = []
    for name, fn in zip(PLOT_FILES, (plot_tracking, plot_alignment, plot_cost), strict=True):
        fn(flight, labels, plots_dir / name)
        out.append(plots_dir / name)
    return out
