"""What `hil fly` adds for replay without lag, kept out of the session runner.

- `tracking_plan`: the plan with `--correction` (checked against the trajectory and controller) and
  `--response-from` (the vehicle's own identified response, `hil.batch.learn.identify_run`);
- `tracking_setup`: the run's correction.csv and the `--lag-switch` monitor;
- `watched`: the run writer as the session sees it, feeding each measured sample to the monitor;
- `tracking_metrics`: metrics.json ``feasible``, ``feedforward`` and ``lag_switch``, and feasible.csv.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence, cast

import numpy as np

from hil.batch.learn import identify_run
from hil.fly.lag_switch import SWITCH_ORDER, LagMonitor
from hil.inputs.correction import check_fits, read_correction, write_correction
from hil.replay.plan import build_plan
from hil.replay.tracking import feasible_scores
from hil.rundir.directory import CORRECTION_CSV, FEASIBLE_CSV, write_feasible_csv

if TYPE_CHECKING:
    from hil.inputs.correction import Correction
    from hil.replay.plan import Plan
    from hil.rundir.directory import RunWriter
    from hil.vehicle.client import MavlinkClient
    from safety.profile import LabProfile
    from trajectories.trajectory import Trajectory


def tracking_plan(opts: Any, traj: Trajectory, profile: LabProfile) -> tuple[Plan, Correction | None]:
    """Return (plan, correction or None) of a fly session (InputError naming a bad file)."""
    correction = None
    if opts.correction is not None:
        correction = read_correction(opts.correction)
        check_fits(correction, traj.id, str(opts.controller), traj.t - float(traj.t[0]))
    model = None
    if opts.response_from is not None:
        model = identify_run(opts.response_from)
    plan = build_plan(traj, profile, opts.feedforward, opts.controller,
                      correction=None if correction is None else correction.delta, model=model)
    return plan, correction


def tracking_setup(opts: Any, plan: Plan, correction: Correction | None, out: Path) -> LagMonitor | None:
    """Write the run's correction.csv (learned mode); return the `--lag-switch` monitor, or None."""
    if correction is not None:
        write_correction(out / CORRECTION_CSV, correction)
    if opts.lag_switch is None:
        return None

    return LagMonitor(opts.lag_switch, str(opts.controller), SWITCH_ORDER, plan.fps)


class _Watched:
    """A run writer whose every added sample also goes to the lag monitor (which may switch the controller)."""

    def __init__(self, writer: RunWriter, monitor: LagMonitor, client: MavlinkClient,
                 log: Callable[[str], None]) -> None:
        self._writer, self._monitor, self._client, self._log = writer, monitor, client, log

    def add(self, t: float, ref: Sequence[float], meas: Sequence[float]) -> None:
        self._writer.add(t, ref, meas)
        self._monitor.feed(t, ref, meas, self._client, self._log)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._writer, name)


def watched(writer: RunWriter, monitor: LagMonitor | None, client: MavlinkClient, log: Callable[[str], None]
            ) -> RunWriter:
    """Return ``writer``, or (with a lag monitor) a writer that feeds the monitor each measured sample."""
    # _Watched proxies every other attribute to the writer: to its callers it is one
    return writer if monitor is None else cast("RunWriter", _Watched(writer, monitor, client, log))


def tracking_metrics(plan: Plan, writer: RunWriter, lag_monitor: LagMonitor | None,
                     asked: Sequence[Sequence[float]] = ()) -> dict[str, Any]:
    """Return metrics.json ``feasible``, ``feedforward`` (the identified delay) and ``lag_switch`` of a flown plan.

    In position mode ``feasible`` is the guard's (``kind`` ``guard``): scored against ``asked``, the positions
    the guard sent for the plan's setpoints (Outcome.asked), as `hil simulate` scores its guarded path.
    """
    out: dict[str, Any] = {} if lag_monitor is None else {"lag_switch": lag_monitor.as_metrics()}
    flight = writer.flight()
    if flight.n < 2:
        return out
    k = np.clip(np.searchsorted(plan.t, flight.t - 1e-9), 0, plan.n - 1)  # flight.csv rows -> setpoints
    if plan.feasible is None or plan.model is None:  # position mode: the guard's shaping is the reference asked for
        if len(asked) >= plan.n:
            sent = np.asarray(asked, dtype=float)[k]
            out["feasible"] = dict(feasible_scores(flight.t, sent, flight.ref, flight.meas), kind="guard")
        return out
    out["feasible"] = dict(feasible_scores(flight.t, plan.feasible.pos[k], flight.ref, flight.meas), kind="feasible")
    out["feedforward"] = plan.model.as_dict()
    write_feasible_csv(writer.directory / FEASIBLE_CSV, flight.t, plan.feasible.pos[k])
    return out
