"""The pre-flight check of a session of several vehicles (`hil check --session`, `hil fly --session`).

Per vehicle: its trajectory placed by its profile plus its offset, the envelope check (exit 3 naming the
vehicle), and its plan (what the session will send). Per pair, on the common clock (t = 0 the common
start tick, `safety.separation`): the references' closest approach and, with ``simulate``, the positions
the in-process emulator predicts for each plan. The first instant a pair comes closer than
``[separation] min_m`` is a `SafetyRefusal` naming the pair, the time and the distance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.batch.simulate import envelope_check, simulate_plan, vehicle_params
from hil.replay.plan import build_plan, fence_problem
from safety.placement import offset_profile
from safety.profile import load_profile
from safety.separation import Approach, closest, first_breach
from trajectories import load_trajectory
from trajectories.errors import SafetyRefusal

if TYPE_CHECKING:
    from hil.inputs.session_file import SessionFile, VehicleEntry
    from hil.replay.plan import Plan
    from safety.profile import LabProfile


@dataclass(frozen=True)
class VehiclePlan:
    """One vehicle of a session, ready to fly: its profile (offset applied) and its plan."""

    entry: VehicleEntry
    profile: LabProfile
    plan: Plan


@dataclass(frozen=True)
class SessionCheck:
    """What the session check found (it raised if it refused)."""

    min_m: float
    reference: Approach | None  # the references' closest approach (None: one vehicle)
    predicted: Approach | None  # the predicted positions' closest approach (None: not simulated)

    def as_dict(self) -> dict[str, Any]:
        """Return the JSON form (session.json, --json)."""
        return {"min_m": self.min_m, "reference": None if self.reference is None else self.reference.as_dict(),
                "predicted": None if self.predicted is None else self.predicted.as_dict()}

    def format(self) -> str:
        """Return the table `hil check --session` prints."""
        lines = [f"separation: min_m {self.min_m:g} m"]
        for a in (self.reference, self.predicted):
            if a is not None:
                lines.append(f"  closest {a.what}: {a.a} / {a.b} {a.distance_m:.3f} m at t = {a.t:.2f} s")
        return "\n".join(lines)


def plan_vehicle(entry: VehicleEntry, feedforward: bool = False) -> VehiclePlan:
    """Return the vehicle's plan; InputError for bad files, SafetyRefusal naming the vehicle for the envelope."""
    traj = load_trajectory(entry.trajectory)
    profile = offset_profile(load_profile(entry.profile), entry.offset)
    vehicle_params(profile)
    report = envelope_check(traj, profile)
    if report.violations:
        raise SafetyRefusal(f"vehicle {entry.name}: {report.refusal_summary()}")
    plan = build_plan(traj, profile, feedforward, str(entry.controller))
    why = fence_problem(plan, profile)
    if why is not None:
        raise SafetyRefusal(f"vehicle {entry.name}: {why}")
    return VehiclePlan(entry, profile, plan)


def check_session(session: SessionFile, *, simulate: bool, feedforward: bool = False) -> SessionCheck:
    """Plan every vehicle and check every pair's separation; return the check, SafetyRefusal if refused."""
    plans = [plan_vehicle(e, feedforward) for e in session.vehicles]
    names = [p.entry.name for p in plans]
    refs = [(p.plan.t, p.plan.pos) for p in plans]
    breach = first_breach(names, refs, session.min_separation_m, "reference")
    if breach is not None:
        raise SafetyRefusal(breach.refusal(session.min_separation_m))
    predicted = None
    if simulate and len(plans) > 1:
        flown = [(p.plan.t, np.asarray(simulate_plan(p.plan, p.profile, str(p.entry.controller)).pos))
                 for p in plans]
        breach = first_breach(names, flown, session.min_separation_m, "predicted")
        if breach is not None:
            raise SafetyRefusal(breach.refusal(session.min_separation_m))
        predicted = closest(names, flown, "predicted")
    return SessionCheck(session.min_separation_m, closest(names, refs, "reference"), predicted)
