"""`hil trajectories list | show | import`: the bundled synthetic trials, one trajectory's figures, importing a tool's
file."""

from __future__ import annotations

import argparse
import json
import sys

ORDER = 10

# trajectories.importers.FORMATS, without importing numpy here
_FORMATS = ("dlc", "kinovea", "tracker", "openpose", "pixels", "c3d")


def register(sub) -> None:
    """Add the `trajectories` parser and its list/show/import subcommands to ``sub``."""
    p = sub.add_parser(
        "trajectories",
        help="list, show and import infant ankle trajectories",
        description="The bundled SYNTHETIC trials (the paper's ids and durations), trajectory figures and plots, and "
                    "importers for video digitizing tools.",
    )
    tsub = p.add_subparsers(dest="action", metavar="ACTION", parser_class=type(p))
    tsub.required = True

    lp = tsub.add_parser("list", help="list the bundled synthetic trials",
                         description="List the 13 bundled synthetic trials: id, duration, fps, samples, character.")
    lp.add_argument("--json", action="store_true", help="machine-readable output")
    lp.set_defaults(func=run)

    sp = tsub.add_parser("show", help="figures of one trajectory (after smoothing), optional plot",
                         description="Duration, fps, samples, x/z ranges, peak speed and acceleration after Kalman/RTS "
                                     "smoothing.")
    sp.add_argument("traj", metavar="TRAJ", help="bundled trial id (e.g. S2-T4) or a trajectory CSV")
    sp.add_argument("--json", action="store_true", help="machine-readable output")
    sp.add_argument("--plot", metavar="PNG", help="write a plot of x(t), z(t) raw vs smoothed and the speed")
    sp.set_defaults(func=run)

    ip = tsub.add_parser("import", help="import a digitizing tool's file into a trajectory CSV",
                         description="Convert DeepLabCut, Kinovea, OSP Tracker, OpenPose or pixel-CSV tracking, or "
                                     "one marker of a C3D motion-capture file, into a kickflight trajectory CSV "
                                     "(metres, z up, seconds).")
    ip.add_argument("src", metavar="SRC", help="the tool's file (an OpenPose JSON folder for --format openpose)")
    ip.add_argument("--format", required=True, choices=_FORMATS, metavar="FMT", help="one of: " + ", ".join(_FORMATS))
    ip.add_argument("--point", metavar="NAME",
                    help='tracked point (default: the only one, else the one named like "ankle")')
    ip.add_argument("--leg", choices=("left", "right"), default=None,
                    help="c3d: the ankle marker of this leg (LANK/RANK, L_Ankle, ...), instead of --point")
    ip.add_argument("--axes", default=None, metavar="H,V|H,L,V",
                    help="c3d, DeepLabCut 3D: the file's axes of the plane of motion, horizontal then up (c3d default "
                         "x,z; -y,z; x,y for a y-up system; DeepLabCut 3D default x,-y), the third axis's range "
                         "reported; or three axes, horizontal, lateral, up (x,y,z; x,-z,y for a y-up system), for a "
                         "3D trajectory (CSV v2)")
    ip.add_argument("--fps", type=float, metavar="F",
                    help="video frame rate (frames/s); required but for c3d, whose POINT:RATE is used")
    ip.add_argument("--m-per-px", type=float, metavar="K",
                    help="scale: metres per pixel (for tracker: per Tracker unit)")
    ip.add_argument("--calib-px", type=float, metavar="N", help="a known length in the image: N pixels ...")
    ip.add_argument("--calib-m", type=float, metavar="M", help="... are M metres")
    ip.add_argument("--min-confidence", type=float, default=0.6, metavar="C",
                    help="frames with confidence below C are low-confidence (default 0.6)")
    ip.add_argument("--low-confidence", choices=("bridge", "refuse"), default="bridge",
                    help="bridge short gaps (<= 0.5 s) by linear interpolation, or refuse the file (default bridge)")
    ip.add_argument("-o", "--out", required=True, metavar="OUT.csv", help="trajectory CSV to write (atomically)")
    ip.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the chosen `trajectories` action; return the exit code."""
    return {"list": _list, "show": _show, "import": _import}[args.action](args)


def _table(rows: list[list[str]], right: set[int]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    out = []
    for r in rows:
        cells = [c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))]
        out.append("  ".join(cells).rstrip())
    return "\n".join(out)


def _list(args: argparse.Namespace) -> int:
    from trajectories import dataset

    items = [
        {"id": tr.id, "duration_s": tr.duration_s, "fps": tr.fps, "samples": tr.samples, "source": "synthetic",
         "character": tr.character}
        for tr in dataset.TRIALS
    ]
    if args.json:
        json.dump(items, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    rows = [["id", "duration_s", "fps", "samples", "source", "character"]]
    rows += [[str(it["id"]), f"{it['duration_s']:.2f}", f"{it['fps']:g}", str(it["samples"]), str(it["source"]),
              str(it["character"])]
             for it in items]
    print(_table(rows, right={1, 2, 3}))
    print(f"{len(items)} synthetic trials: the paper's ids and durations, generated (see trajectories/data/README.md); "
          "not the paper's data")
    return 0


def _figures(traj, sm) -> dict:
    import numpy as np

    return {
        "id": traj.id,
        "source": traj.source,
        "fps": traj.fps,
        "samples": traj.n,
        "duration_s": round(traj.duration, 6),
        "x_range_m": [round(float(traj.x.min()), 6), round(float(traj.x.max()), 6)],
        "z_range_m": [round(float(traj.z.min()), 6), round(float(traj.z.max()), 6)],
        **({} if traj.y is None else {"y_range_m": [round(float(traj.y.min()), 6), round(float(traj.y.max()), 6)]}),
        "peak_speed_mps": round(float(np.max(sm.speed)), 4),
        "peak_accel_mps2": round(float(np.max(sm.accel)), 3),
        "smoothing": {"method": "filterpy Kalman (constant acceleration) + RTS smoother",
                      "meas_sd_m": round(sm.meas_sd, 7)},
    }


def _show(args: argparse.Namespace) -> int:
    from trajectories import load_trajectory
    from trajectories.smoothing import smooth

    traj = load_trajectory(args.traj)
    sm = smooth(traj)
    fig = _figures(traj, sm)
    if args.plot:
        _plot(traj, sm, args.plot)
        fig["plot"] = args.plot
    if args.json:
        json.dump(fig, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    xr, zr = fig["x_range_m"], fig["z_range_m"]
    rows = [
        ["trajectory", fig["id"]],
        ["source", fig["source"]],
        ["fps", f"{fig['fps']:g}"],
        ["samples", str(fig["samples"])],
        ["duration", f"{fig['duration_s']:.2f} s"],
        ["x range", f"{xr[0]:+.4f} .. {xr[1]:+.4f} m  ({(xr[1] - xr[0]) * 100:.1f} cm)"],
        ["z range", f"{zr[0]:+.4f} .. {zr[1]:+.4f} m  ({(zr[1] - zr[0]) * 100:.1f} cm)"],
        ["peak speed", f"{fig['peak_speed_mps']:.3f} m/s (smoothed)"],
        ["peak accel", f"{fig['peak_accel_mps2']:.2f} m/s^2 (smoothed)"],
    ]
    if "y_range_m" in fig:  # a 3D trajectory
        yr = fig["y_range_m"]
        rows.insert(6, ["y range", f"{yr[0]:+.4f} .. {yr[1]:+.4f} m  ({(yr[1] - yr[0]) * 100:.1f} cm)"])
    if args.plot:
        rows.append(["plot", args.plot])
    print(_table(rows, right=set()))
    return 0


def _plot(traj, sm, path: str) -> None:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from trajectories.csvio import write_text_atomic
    from trajectories.errors import InputError

    if not path.lower().endswith(".png"):
        raise InputError(f"--plot: {path}: the plot is a PNG; name it *.png")
    series = [(traj.x, sm.x, "x"), (traj.z, sm.z, "z")]
    if traj.y is not None and sm.y is not None:  # a 3D trajectory: y between x and z
        series.insert(1, (traj.y, sm.y, "y"))
    fig, axes = plt.subplots(len(series) + 1, 1, figsize=(9, 7 if len(series) == 2 else 9), sharex=True)
    for ax, (raw, smooth_, name) in zip(axes, series, strict=False):
        ax.plot(traj.t, raw * 100, ".", ms=2.5, color="0.55", label="digitized (raw)")
        ax.plot(sm.t, smooth_ * 100, "-", lw=1.2, color="C0", label="Kalman + RTS smoothed")
        ax.set_ylabel(f"{name} [cm]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].plot(sm.t, sm.speed, "-", lw=1.0, color="C3")
    axes[-1].set_ylabel("speed [m/s]")
    axes[-1].set_xlabel("t [s]")
    axes[-1].grid(alpha=0.3)
    label = f" ({traj.source})" if traj.source else ""
    axes[0].set_title(f"{traj.id}{label}: {traj.n} samples at {traj.fps:g} fps, peak {float(sm.speed.max()):.2f} m/s")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_text_atomic(path, buf.getvalue())


def _import(args: argparse.Namespace) -> int:
    from trajectories.csvio import write_csv
    from trajectories.importers import import_file

    traj = import_file(
        args.src, args.format, point=args.point, fps=args.fps, m_per_px=args.m_per_px, calib_px=args.calib_px,
        calib_m=args.calib_m, min_confidence=args.min_confidence, low_confidence=args.low_confidence,
        leg=args.leg, axes=args.axes,
    )
    write_csv(traj, args.out)
    md = traj.metadata
    print(
        f"imported {args.src} ({args.format}, point {md.get('point')}): {traj.n} samples, {traj.duration:.2f} s at "
        f"{traj.fps:g} fps,"
        f" bridged {md.get('bridged_frames')} / trimmed {md.get('trimmed_frames')} low-confidence frames -> {args.out}"
        + (" (3D, CSV v2)" if traj.y is not None else "")
    )
    if "off_plane_range_m" in md:
        span_mm = float(md["off_plane_range_m"]) * 1000
        print(f"  off the plane ({md['off_plane_axis']}): the marker spans {span_mm:.1f} mm, which a trajectory in "
              f"the plane leaves out")
    return 0
