"""`hil tune`: search a controller's gains, by the firmware's parameter names, over a set of trials (optuna).

A study asks optuna's TPE sampler (seeded: ``--seed``) for gain sets, flies
each over the whole trial set on the in-process emulator (``hil.batch.tune_eval``:
one *evaluation*), and tells it the objective (mean MSE, DTW or |lag| over
the trials, x and z) and the constraints (motor saturation bound, stable
hover, fence respected), which the sampler uses to prefer feasible regions.
The defaults are the first evaluation, so the result is never worse than
them on the search set.

Evaluations go out in batches of ``batch`` (the sampler proposes a batch,
the executor's workers fly it in chunks, one chunk per worker); the next
batch is asked before the previous one is told, so the parent's sampling
overlaps the workers' flying. The order of asks and tells is fixed, never
timing-dependent, so a seed gives the same study on any executor and any
number of workers. The search flies each trial's first ``window_s``
seconds; the best gain set and the defaults are then flown over the whole
trials (as `hil simulate` does: 2 s settle) for the report.
"""

from __future__ import annotations

import gc
import math
import sys
import time
import warnings
from dataclasses import dataclass
from typing import Any, Sequence, TextIO

import hil.batch.simulate
from firmware_model.crazyflie.controllers import CONTROLLERS
from firmware_model.crazyflie.firmware_params import FIRMWARE_PARAMS
from firmware_model.px4.params import gain_range
from hil.batch.executor import open_executor
from hil.batch.tune_eval import DIVERGED, OBJECTIVES, Evaluation, TrialSet, evaluate_one, prepare
from hil.scoring.dtw import warm_up
from trajectories.errors import FlightAborted, InputError

# The gains searched per controller (the firmware's names; an x name stands for x and y) and their range as
# factors of the default, log-uniform. Position/velocity loop gains: what sets the tracking lag.
SPACE: dict[str, tuple[tuple[str, float, float], ...]] = {
    "pid": (("posCtlPid.xKp", 0.25, 4.0), ("posCtlPid.zKp", 0.25, 4.0), ("velCtlPid.vxKp", 0.25, 4.0),
            ("velCtlPid.vzKp", 0.25, 4.0), ("velCtlPid.vxKi", 0.25, 4.0), ("posCtlPid.xVelMax", 0.5, 3.0)),
    "mellinger": (("ctrlMel.kp_xy", 0.25, 4.0), ("ctrlMel.kd_xy", 0.25, 4.0), ("ctrlMel.ki_xy", 0.25, 4.0),
                  ("ctrlMel.kp_z", 0.25, 4.0), ("ctrlMel.kd_z", 0.25, 4.0), ("ctrlMel.ki_z", 0.25, 4.0)),
    "lee": (("ctrlLee.Kpos_Px", 0.25, 4.0), ("ctrlLee.Kpos_Dx", 0.25, 4.0), ("ctrlLee.Kpos_Pz", 0.25, 4.0),
            ("ctrlLee.Kpos_Dz", 0.25, 4.0), ("ctrlLee.KR_x", 0.5, 2.0), ("ctrlLee.Kw_x", 0.5, 2.0)),
}
UNITS = {"mse": "m^2", "dtw": "m", "lag": "s"}
CONSTRAINTS = ("saturation", "hover", "fence")  # Evaluation.constraints, in order
# evaluations: one evaluates every trial (13 bundled, ~1 s each in-process on one core), so 10,000 is
# days of a 2-core machine; the search converges within a few hundred (default 200). More is a typo.
MAX_BUDGET = 10_000


@dataclass(frozen=True)
class TuneConfig:
    """Everything a study depends on (with the seed, it fixes the result)."""

    specs: tuple[str, ...]
    controller: str
    budget: int  # evaluations
    objective: str  # mse | dtw | lag
    seed: int
    profile_path: str | None = None
    feedforward: bool = False
    window_s: float | None = 15.0  # s of each trial flown while searching (None: whole trials)
    settle_s: float = 0.5  # s of hover before each trial while searching
    max_saturation: float = 0.01  # fraction of ticks a motor may sit at the PWM cap
    batch: int = 8  # evaluations proposed at once


@dataclass(frozen=True)
class TrialRecord:
    """One evaluation of the study."""

    number: int
    params: dict[str, float]  # firmware name -> value
    evaluation: Evaluation


@dataclass(frozen=True)
class TuneResult:
    """A finished study and the validation of its best gain set."""

    config: TuneConfig
    records: tuple[TrialRecord, ...]
    best: TrialRecord
    defaults: dict[str, float]  # firmware name -> default value
    best_full: Evaluation  # best gains over the whole trials
    default_full: Evaluation  # defaults over the whole trials
    trial_ids: tuple[str, ...]
    wall_s: float
    executor: str

    def model_gains(self) -> dict[str, float]:
        """Return the best gain set by emulated gain name (what GAINS.toml stores, in firmware names)."""
        return to_model(self.config.controller, self.best.params)


def space(controller: str) -> list[tuple[str, float, float, float]]:
    """Return ``controller``'s search space: (firmware name, default, low, high).

    Each range is cut to the band the vehicle accepts over PARAM_SET
    (``firmware_model.px4.params.gain_range``), so every GAINS.toml flies.
    """
    spec = CONTROLLERS[controller]
    defaults = {g.name: g.default for g in spec.gains}
    table = FIRMWARE_PARAMS[controller]
    out = []
    for fw, lo, hi in SPACE[controller]:
        d = defaults[table[fw]]
        vlo, vhi = gain_range(table[fw], d)
        out.append((fw, d, max(d * lo, vlo), min(d * hi, vhi)))
    return out


def to_model(controller: str, params: dict[str, float]) -> dict[str, float]:
    """Return firmware-named ``params`` as emulated gain names."""
    table = FIRMWARE_PARAMS[controller]
    return {table[fw]: float(v) for fw, v in params.items()}


def check_config(cfg: TuneConfig) -> None:
    """Refuse a bad configuration (InputError naming the option) before anything runs."""
    if cfg.controller not in SPACE:
        raise InputError(f"--controller: unknown controller {cfg.controller!r} (have: {', '.join(SPACE)})")
    if cfg.objective not in OBJECTIVES:
        raise InputError(f"--objective: expected one of {', '.join(OBJECTIVES)}, got {cfg.objective!r}")
    if not 1 <= cfg.budget <= MAX_BUDGET:
        raise InputError(f"--budget: must be 1..{MAX_BUDGET}, got {cfg.budget}")
    if cfg.batch < 1:
        raise InputError(f"--batch: must be at least 1, got {cfg.batch}")
    if cfg.window_s is not None and not (math.isfinite(cfg.window_s) and cfg.window_s >= 1.0):
        raise InputError(f"--window: must be at least 1 s, got {cfg.window_s}")
    if not (math.isfinite(cfg.max_saturation) and 0.0 <= cfg.max_saturation <= 1.0):
        raise InputError(f"--max-saturation: must be within 0..1, got {cfg.max_saturation}")
    if not cfg.specs:
        raise InputError("TRAJ: no trajectories to tune on")


def _trial_set(cfg: TuneConfig, window_s: float | None, settle_s: float, search: bool = True) -> TrialSet:
    return TrialSet(cfg.specs, cfg.controller, cfg.feedforward, cfg.profile_path, window_s, settle_s,
                    cfg.max_saturation, stop_on_violation=search)


def _study(cfg: TuneConfig) -> Any:
    import optuna  # lazy: optuna (~0.5 s to import), only when this runs

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    # Constraints reach the sampler through Trial.set_constraint (optuna >= 5), set before each tell.
    sampler = optuna.samplers.TPESampler(seed=cfg.seed, multivariate=True,
                                         n_startup_trials=max(1, min(20, cfg.budget // 5)))
    return optuna.create_study(direction="minimize", sampler=sampler)


class _Reporter:
    def __init__(self, cfg: TuneConfig, stream: TextIO | None) -> None:
        self.cfg, self.stream, self.start = cfg, stream or sys.stderr, time.perf_counter()

    def batch(self, records: Sequence[TrialRecord], best: TrialRecord | None) -> None:
        b = "none feasible yet" if best is None else f"best {best.evaluation.objective:.6g} (#{best.number})"
        d = records[0].evaluation.objective
        self.stream.write(f"tune: {len(records)}/{self.cfg.budget} evaluations, {self.cfg.objective} {b}, "
                          f"defaults {d:.6g} {UNITS[self.cfg.objective]} [{time.perf_counter() - self.start:.1f} s]\n")
        self.stream.flush()


def _best(records: Sequence[TrialRecord]) -> TrialRecord | None:
    ok = [r for r in records if r.evaluation.feasible]
    return min(ok, key=lambda r: (r.evaluation.objective, r.number)) if ok else None


def _search(cfg: TuneConfig, ex: Any, report: _Reporter) -> list[TrialRecord]:
    import optuna  # lazy: optuna (~0.5 s to import), only when this runs

    dists = {fw: optuna.distributions.FloatDistribution(lo, hi, log=True) for fw, _, lo, hi in space(cfg.controller)}
    study = _study(cfg)
    study.enqueue_trial({fw: d for fw, d, _, _ in space(cfg.controller)})
    ts = _trial_set(cfg, cfg.window_s, cfg.settle_s)
    records: list[TrialRecord] = []
    pending: tuple[list[Any], Any] | None = None
    asked = 0
    while asked < cfg.budget or pending is not None:
        nxt = None
        if asked < cfg.budget:
            trials = [study.ask(dists) for _ in range(min(cfg.batch, cfg.budget - asked))]
            asked += len(trials)
            items = [(ts, cfg.objective, tuple(sorted(to_model(cfg.controller, t.params).items())), ())
                     for t in trials]
            nxt = (trials, ex.start(evaluate_one, items, chunk=math.ceil(len(items) / ex.workers)))
        if pending is not None:
            trials, work = pending
            for trial, ev in zip(trials, work.results(), strict=True):
                if not isinstance(ev, Evaluation):  # the task itself failed (WorkerError)
                    raise FlightAborted(f"tune: evaluation {trial.number} failed: {ev.message}")
                for key, value in zip(CONSTRAINTS, ev.constraints, strict=True):
                    trial.set_constraint(key, value)
                study.tell(trial, ev.objective if math.isfinite(ev.objective) else DIVERGED)
                records.append(TrialRecord(trial.number, dict(trial.params), ev))
            report.batch(records, _best(records))
        pending = nxt
    return records


def run_tune(cfg: TuneConfig, executor: str | None = None, jobs: int | None = None,
             progress_stream: TextIO | None = None) -> TuneResult:
    """Run the study of ``cfg`` on ``executor`` ("local"/None or "dask://HOST:PORT"); return the result.

    Raises InputError on a bad configuration or trial, FlightAborted when no
    gain set (the defaults included) met the constraints.
    """
    check_config(cfg)
    trial_ids = tuple(t.id for t in prepare(_trial_set(cfg, cfg.window_s, cfg.settle_s)).trials)
    if len(set(trial_ids)) != len(trial_ids):
        raise InputError("TRAJ: a trajectory is given twice")
    start = time.perf_counter()
    with open_executor(executor, jobs, _Warm(cfg.controller, cfg.objective == "dtw")) as ex:
        records = _search(cfg, ex, _Reporter(cfg, progress_stream))
        best = _best(records)
        if best is None:
            raise FlightAborted(f"tune: none of the {len(records)} gain sets met the constraints "
                                f"(defaults: {_why(records[0].evaluation)})")
        full = _trial_set(cfg, None, 2.0, search=False)
        items = [(full, cfg.objective, tuple(sorted(to_model(cfg.controller, p).items())), ("mse", "lag"))
                 for p in (best.params, records[0].params)]
        best_full, default_full = ex.map(evaluate_one, items)
        name = ex.name
    if not isinstance(best_full, Evaluation) or not isinstance(default_full, Evaluation):
        raise FlightAborted("tune: the validation over the whole trials failed")
    defaults = {fw: d for fw, d, _, _ in space(cfg.controller)}
    return TuneResult(cfg, tuple(records), best, defaults, best_full, default_full, trial_ids,
                      time.perf_counter() - start, name)


def _why(ev: Evaluation) -> str:
    if ev.error:
        return ev.error
    names = ("motor saturation", "hover", "fence")  # CONSTRAINTS, in words
    over = [f"{n} over by {c:.4g}" for n, c in zip(names, ev.constraints, strict=True) if c > 0.0]
    return ", ".join(over) or "feasible"


@dataclass(frozen=True)
class _Warm:
    """Load the controller's kernel (and the pipeline) in every worker before the first batch."""

    controller: str
    dtw: bool = False  # the objective is DTW: load its compiled distance too

    def __call__(self) -> None:
        hil.batch.simulate.warm_up([self.controller])
        if self.dtw:
            warm_up()
        gc.freeze()
