"""The run directory of `simulate`, `fly` and each run of `campaign` (docs/CONTRACT.md).

    DIR/flight.csv    t,ref_x,ref_y,ref_z,x,y,z   one row per setpoint, lab frame z up, m, s
    DIR/metrics.json  the CONTRACT.md layout, written atomically by ``finish``
    DIR/report.md     written atomically by ``finish`` / ``render_report``
    DIR/plots/*.png   ``hil.rundir.plots.PLOT_FILES``
    DIR/params.json   every parameter in force (``hil.rundir.params``), written by the caller first

flight.csv is written incrementally: rows are queued and written as whole
lines with one ``os.write`` at least every ``flush_interval_s`` (0.5 s), so
a crash or kill -9 of the process leaves a valid CSV missing at most the last
second (the kernel holds what was written). A background thread then fsyncs
the file, so an OS crash loses little more, without the caller -- `hil
fly`'s 30 Hz send loop -- ever waiting on the disk. ``ref`` is the trajectory placed in the lab (what the infant did),
before the guard's shaping: the score is against the infant, as in the paper.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import numpy as np

from hil.replay.plan import RunMode
from hil.rundir.params import read_params
from hil.rundir.plots import FenceBox, PlotLabels, write_plots
from hil.rundir.report import render_markdown
from hil.scoring.metrics import Flight, Scores, score, scored_axes
from trajectories.errors import InputError, values
from trajectories.files import MAX_RUN_FILE_BYTES, read_input_json, read_input_text

if TYPE_CHECKING:
    from safety.profile import LabProfile
    from trajectories.trajectory import Trajectory

FLIGHT_CSV = "flight.csv"
METRICS_JSON = "metrics.json"
REPORT_MD = "report.md"
FEASIBLE_CSV = "feasible.csv"  # t,x,y,z: the feasible reference of a feedforward/learned run (hil.replay.tracking)
CORRECTION_CSV = "correction.csv"  # the `hil learn` correction a learned run flew with (hil.inputs.correction format)
PLOTS_DIR = "plots"
FLIGHT_COLUMNS = ("t", "ref_x", "ref_y", "ref_z", "x", "y", "z")
MODES = values(RunMode)
# metrics.json keys in CONTRACT.md order; extra keys a caller adds follow them.
METRICS_KEYS = ("trajectory", "controller", "mode", "vehicle", "mse", "dtw", "samples", "duration_s", "lag_s",
                "setpoint_rate_hz", "send_jitter_ms", "safety")
NO_JITTER = {"p50": None, "p99": None, "max": None}  # in-process: no link, nothing measured
_ROW_FMT = ",".join(["%.6f"] * len(FLIGHT_COLUMNS)) + "\n"  # flight.csv row, as ``RunWriter.add`` formats it


def fence_record(profile: LabProfile) -> dict[str, Any]:
    """Return metrics.json's ``fence`` entry (the lab box the run was flown in, m) from a LabProfile."""
    f = profile.fence
    return {"min": [float(v) for v in f.min], "max": [float(v) for v in f.max], "margin": float(f.margin)}


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file, fsync and rename: readers see old or new, never half."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:  # a full disk (or an interrupt): no temporary file is left beside the old one
        tmp.unlink(missing_ok=True)
        raise


@dataclass(frozen=True)
class Metrics:
    """The content of metrics.json (CONTRACT.md); ``as_dict`` gives the exact layout."""

    trajectory: str
    controller: str
    mode: str  # "position" | "feedforward"
    vehicle: str  # "in-process" | "emulated" | a MAVLink URL
    mse: Mapping[str, float | None]  # m^2 per axis x, z
    dtw: Mapping[str, float | None]  # m per axis x, z
    samples: int
    duration_s: float  # s
    lag_s: Mapping[str, float | None]  # s per axis, + = response late
    setpoint_rate_hz: float | None  # Hz, setpoints sent (or applied) per second
    send_jitter_ms: Mapping[str, float | None]  # p50, p99, max of send time minus deadline
    safety: Mapping[str, Any]  # clamped, breaches, failsafe
    extra: Mapping[str, Any] = field(default_factory=dict)  # keys beyond the contract, kept in order

    def as_dict(self) -> dict[str, Any]:
        """Return the metrics.json object, contract keys first in contract order."""
        out = {k: getattr(self, k) for k in METRICS_KEYS}
        for k in ("mse", "dtw", "lag_s", "send_jitter_ms", "safety"):
            out[k] = dict(out[k])
        out.update(self.extra)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str) -> "Metrics":
        """Return Metrics from a parsed metrics.json; InputError naming ``where`` and the key if one is missing."""
        if not isinstance(data, Mapping):
            raise InputError(f"{where}: expected a JSON object")
        missing = [k for k in METRICS_KEYS if k not in data]
        if missing:
            raise InputError(f"{where}: missing key {missing[0]!r}")
        for k in ("mse", "dtw", "lag_s", "send_jitter_ms", "safety"):
            if not isinstance(data[k], Mapping):
                raise InputError(f"{where}: {k}: expected an object")
        return cls(**{k: data[k] for k in METRICS_KEYS}, extra={k: v for k, v in data.items() if k not in METRICS_KEYS})


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def build_metrics(*, trajectory: str, controller: str, mode: str, vehicle: str, flight: Flight,
                  scores: Scores | None, extra: Mapping[str, Any] | None = None) -> Metrics:
    """Return the Metrics of a finished run; ``extra`` overrides rate/jitter/safety and adds keys."""
    extra = dict(extra or {})
    dur = float(flight.t[-1] - flight.t[0]) if flight.n >= 2 else 0.0
    rate = (flight.n - 1) / dur if dur > 0 else None
    axes = scores.axes if scores is not None else scored_axes(flight.ref)  # y only for a 3D run (CONTRACT.md)
    per = {name: {a: (None if scores is None else _finite_or_none(getattr(scores.axis(a), name))) for a in axes}
           for name in ("mse", "dtw", "lag_s")}
    safety = {"clamped": 0, "breaches": 0, "failsafe": None}
    safety.update(extra.pop("safety", {}) or {})
    return Metrics(
        trajectory=trajectory, controller=controller, mode=mode, vehicle=vehicle,
        mse=per["mse"], dtw=per["dtw"], samples=flight.n, duration_s=dur, lag_s=per["lag_s"],
        setpoint_rate_hz=extra.pop("setpoint_rate_hz", rate),
        send_jitter_ms=dict(extra.pop("send_jitter_ms", None) or NO_JITTER),
        safety=safety, extra=extra,
    )


class RunWriter:
    """Create a run directory, append flight.csv rows as they come, and finish it with metrics, report, plots."""

    def __init__(self, directory: str | os.PathLike, *, trajectory: Trajectory | str, controller: str, mode: str,
                 vehicle: str,
                 flush_interval_s: float = 0.5) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.directory = Path(directory)
        self.trajectory = str(getattr(trajectory, "id", trajectory))
        self.controller, self.mode, self.vehicle = controller, mode, vehicle
        self._interval = flush_interval_s
        try:
            (self.directory / PLOTS_DIR).mkdir(parents=True, exist_ok=True)
            self._fd: int | None = os.open(self.directory / FLIGHT_CSV, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as exc:
            raise InputError(f"{self.directory}: cannot create the run directory: {exc.strerror}") from exc
        os.write(self._fd, (",".join(FLIGHT_COLUMNS) + "\n").encode())
        os.fsync(self._fd)
        self._pending: list[str] = []
        self._rows: list[list[float]] = []
        self._last_flush = time.monotonic()
        self._fd_lock = threading.Lock()  # the fsync thread never syncs a closed descriptor
        self._sync_wanted = threading.Event()
        self._syncer: threading.Thread | None = None
        self._size = os.lseek(self._fd, 0, os.SEEK_CUR)  # bytes of whole lines in flight.csv
        self.error: str | None = None  # the write error that stopped flight.csv (a full disk): rows kept in memory

    @property
    def samples(self) -> int:
        """Rows added so far."""
        return len(self._rows)

    def add(self, t: float, ref_xyz: Sequence[float], meas_xyz: Sequence[float]) -> None:
        """Append one row (s, m, m); written out with the next flush (at most ``flush_interval_s`` later)."""
        cells = [f"{t:.6f}"] + [f"{v:.6f}" for v in ref_xyz] + [f"{v:.6f}" for v in meas_xyz]
        if len(cells) != 7:
            raise ValueError("ref_xyz and meas_xyz must have 3 values each")
        # The reader (`hil report`) refuses these, so the writer refuses them first:
        # skip a row without a measurement rather than writing NaN.
        vals = [float(c) for c in cells]
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"flight.csv row at t={t}: non-finite value in {cells}")
        if self._rows and vals[0] <= self._rows[-1][0]:
            raise ValueError(f"flight.csv row at t={t}: t must increase (previous {self._rows[-1][0]})")
        self._pending.append(",".join(cells) + "\n")
        # Score what the file holds, so `hil report` reproduces the same numbers.
        self._rows.append(vals)
        if time.monotonic() - self._last_flush >= self._interval:
            self.flush()

    def add_many(self, t: np.ndarray, ref: np.ndarray, meas: np.ndarray) -> None:
        """Append many rows at once: ``t`` (n,), ``ref`` and ``meas`` (n, 3)."""
        rows = np.column_stack([np.asarray(t, dtype=float).reshape(-1), np.asarray(ref, dtype=float).reshape(-1, 3),
                                np.asarray(meas, dtype=float).reshape(-1, 3)])
        bad = ~np.isfinite(rows).all(axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            raise ValueError(f"flight.csv row at t={rows[k, 0]}: non-finite value in {rows[k].tolist()}")
        # One %-format per row (as ``add`` writes them), then the values parsed back from that text, so the
        # scores are of what the file holds, exactly as row-by-row ``add`` would store them.
        lines = [_ROW_FMT % tuple(r) for r in rows.tolist()]
        text = "".join(lines)
        vals = np.array(text.replace("\n", ",").split(",")[:-1], dtype=float).reshape(-1, 7)
        prev = self._rows[-1][0] if self._rows else -math.inf
        if vals.shape[0] and not (vals[0, 0] > prev and np.all(np.diff(vals[:, 0]) > 0.0)):
            raise ValueError("flight.csv rows: t must increase")
        self._pending.append(text)
        self._rows.extend(vals.tolist())
        self.flush()

    def flush(self) -> None:
        """Write queued rows as whole lines (one write) and ask the background thread to fsync them."""
        fd = self._fd
        if fd is None:
            return
        if self._pending:
            data = "".join(self._pending).encode()
            self._pending.clear()
            if self.error is None and self._write_lines(fd, data):
                if self._syncer is None:
                    self._syncer = threading.Thread(target=self._sync_loop, name="flight.csv fsync", daemon=True)
                    self._syncer.start()
                self._sync_wanted.set()
        self._last_flush = time.monotonic()

    def _write_lines(self, fd: int, data: bytes) -> bool:
        """Append whole lines to ``fd``; on a write error keep the file at its last whole line and return False."""
        written = 0
        try:
            while written < len(data):  # a short write (the disk filled part way): the next one says why
                written += os.write(fd, data[written:])
        except OSError as exc:
            self.error = f"{FLIGHT_CSV}: {exc.strerror or exc}"
            self._size += data.rfind(b"\n", 0, written) + 1
            try:
                os.ftruncate(fd, self._size)  # no torn row: `hil report` reads what was whole
            except OSError:
                pass
            return False
        self._size += len(data)
        return True

    def _sync_loop(self) -> None:
        while True:
            self._sync_wanted.wait()
            self._sync_wanted.clear()
            with self._fd_lock:
                if self._fd is None:
                    return
                try:
                    os.fsync(self._fd)
                except OSError as exc:
                    self.error = self.error or f"{FLIGHT_CSV}: {exc.strerror or exc}"

    def close(self) -> None:
        """Flush, fsync and close flight.csv (idempotent); the directory stays without metrics if ``finish`` never
        ran."""
        if self._fd is None:
            return
        self.flush()
        with self._fd_lock:
            try:
                os.fsync(self._fd)
            except OSError as exc:
                self.error = self.error or f"{FLIGHT_CSV}: {exc.strerror or exc}"
            os.close(self._fd)
            self._fd = None
        if self._syncer is not None:
            self._sync_wanted.set()
            self._syncer.join()

    def __enter__(self) -> "RunWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def flight(self) -> Flight:
        """Return the rows added so far as a Flight."""
        rows = np.asarray(self._rows, dtype=float).reshape(-1, 7)
        return Flight(t=rows[:, 0], ref=rows[:, 1:4], meas=rows[:, 4:7])

    def finish(self, extra_metrics: Mapping[str, Any] | None = None, plots: bool = True) -> Metrics:
        """Close flight.csv, score it, write metrics.json, report.md and plots; return the Metrics.

        ``extra_metrics`` may set ``setpoint_rate_hz``, ``send_jitter_ms``
        (p50/p99/max in ms), ``safety`` (clamped, breaches, failsafe) and add
        keys of its own. With fewer than 2 rows the scores are null.
        """
        self.close()
        flight = self.flight()
        scores = score(flight) if flight.n >= 2 else None
        metrics = build_metrics(trajectory=self.trajectory, controller=self.controller, mode=self.mode,
                                vehicle=self.vehicle, flight=flight, scores=scores, extra=extra_metrics)
        write_atomic(self.directory / METRICS_JSON, json.dumps(metrics.as_dict(), indent=2) + "\n")
        _write_report(self.directory, flight, metrics, plots)
        return metrics


def _write_report(directory: Path, flight: Flight, metrics: Metrics, plots: bool) -> None:
    written: list[Path] = []
    if plots:
        switches = tuple((float(e["t"]), f"{e['from_controller']} -> {e['to_controller']}")
                         for e in (metrics.extra.get("lag_switch") or {}).get("switches", []))
        fly = metrics.extra.get("fly") or {}
        aborted = (fly.get("reason") or "aborted") if fly.get("result") == "aborted" else None
        labels = PlotLabels(trajectory=metrics.trajectory, controller=metrics.controller, mode=metrics.mode,
                            mse=metrics.mse, dtw=metrics.dtw, lag_s=metrics.lag_s,
                            fence=FenceBox.from_dict(metrics.extra.get("fence")), aborted=aborted,
                            feasible=read_feasible_csv(directory / FEASIBLE_CSV, flight.n), switches=switches)
        written = write_plots(flight, labels, directory / PLOTS_DIR)
    extra_files = sorted(p.name for p in directory.iterdir()
                         if p.is_file() and p.name not in (FLIGHT_CSV, METRICS_JSON, REPORT_MD)
                         and not p.name.startswith("."))
    note = "Too few samples for figures." if plots else "Figures not rendered; `hil report DIR` renders them."

    write_atomic(directory / REPORT_MD, render_markdown(metrics.as_dict(), written, extra_files, no_plots=note,
                                                        params=read_params(directory)))


def read_flight_csv(path: str | os.PathLike) -> Flight:
    """Return the Flight in a flight.csv; InputError naming the file and line on any malformed row."""
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        raise InputError(f"{path}: missing")
    text = read_input_text(path, "flight.csv of a run directory", MAX_RUN_FILE_BYTES)
    lines = text.splitlines()
    if not lines or lines[0].strip() != ",".join(FLIGHT_COLUMNS):
        raise InputError(f"{path} line 1: expected the header {','.join(FLIGHT_COLUMNS)}")
    rows: list[list[float]] = []
    for no, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != 7:
            raise InputError(f"{path} line {no}: expected 7 values, got {len(cells)}")
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            raise InputError(f"{path} line {no}: not a number in {line.strip()!r}") from None
        if not all(math.isfinite(v) for v in vals):
            raise InputError(f"{path} line {no}: non-finite value")
        if rows and vals[0] <= rows[-1][0]:
            raise InputError(f"{path} line {no}: t must increase")
        rows.append(vals)
    arr = np.asarray(rows, dtype=float).reshape(-1, 7)
    return Flight(t=arr[:, 0], ref=arr[:, 1:4], meas=arr[:, 4:7])


def read_metrics_json(path: str | os.PathLike) -> Metrics:
    """Return the Metrics in a metrics.json; InputError naming the file (and line) when missing or malformed."""
    return Metrics.from_dict(read_json_file(path, "metrics.json of a run directory"), str(path))


def read_json_file(path: str | os.PathLike, what: str) -> Any:
    """Return the JSON document in run directory file ``path``; InputError naming the file (and line) otherwise."""
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        raise InputError(f"{path}: missing (the run did not finish)")
    return read_input_json(path, what, MAX_RUN_FILE_BYTES)


def render_report(directory: str | os.PathLike) -> Metrics:
    """Re-render report.md and plots/*.png of a run directory from its flight.csv and metrics.json."""
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"{directory}: no such run directory")
    if not (directory / FLIGHT_CSV).exists() and (directory / "summary.csv").exists():
        runs = sorted(p.name for p in directory.iterdir() if (p / FLIGHT_CSV).exists())
        example = f" (e.g. {directory / runs[0]})" if runs else ""
        raise InputError(f"{directory}: a campaign directory, not a run directory; give one of its runs{example}")
    flight = read_flight_csv(directory / FLIGHT_CSV)
    metrics = read_metrics_json(directory / METRICS_JSON)
    (directory / PLOTS_DIR).mkdir(exist_ok=True)
    _write_report(directory, flight, metrics, plots=True)
    return metrics


def write_feasible_csv(path: str | os.PathLike, t: np.ndarray, pos: np.ndarray) -> None:
    """Write the feasible reference (t s, x, y, z m) of a run next to its flight.csv."""
    rows = [f"{a:.6f},{b[0]:.6f},{b[1]:.6f},{b[2]:.6f}"
            for a, b in zip(np.asarray(t).tolist(), np.asarray(pos).tolist(), strict=True)]
    write_atomic(Path(path), "t,x,y,z\n" + "\n".join(rows) + "\n")


def read_feasible_csv(path: str | os.PathLike, n: int) -> np.ndarray | None:
    """Return the (n, 3) positions of a run's feasible.csv, or None when absent or of another length."""
    p = Path(path)
    if not p.exists():
        return None
    try:
        arr = np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
    except ValueError:
        return None
    return arr[:, 1:4] if arr.shape == (n, 4) else None
