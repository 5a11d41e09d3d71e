"""`hil check TRAJ [--profile LAB.toml] [--controller C] [--gains GAINS.toml] [--json]`: the pre-flight check.

Exit 0 when the trajectory may fly (warnings allowed), 3 when the safety
check refuses it (each violation named with time, value and limit), 2 for a
malformed trajectory or profile.

Besides the envelope (safety.envelope), the vehicle's mass is compared with
each controller's model mass (`hil.batch.mass`): a difference over 1 g is a
warning line on stderr, priced by flying the trial both ways in-process (not
when the check refuses it), and the JSON field ``mass``; never an exit code.
Kicks beyond the vehicle's bandwidth (`hil.replay.bandwidth`: the feasible
reference flies them smaller) are a warning line each on stderr (not when the
check refuses the trial) and the JSON field ``bandwidth``; never an exit code.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from firmware_model.options import Controller
from trajectories.errors import values

if TYPE_CHECKING:
    from hil.replay.bandwidth import Attenuation
    from safety.envelope import VehicleEnvelope
    from safety.profile import LabProfile
    from trajectories.trajectory import Trajectory

ORDER = 20


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `check` subcommand."""
    p = sub.add_parser(
        "check",
        help="check a trajectory against the lab's fence, limits and the vehicle (exit 3 if refused)",
        description=(
            "Place TRAJ in the lab as the profile says, smooth it, run it through the safety guard "
            "and report: fence containment with the margin, peak speed and acceleration against the "
            "limits, how far the guard's shaping moves the setpoints, the tilt and thrust the vehicle "
            "would need, frame rate and duration. Exit 0: may fly (warnings are tracking consequences); "
            "exit 3: refused (leaves the fence minus the margin, or shaping moves a setpoint more than "
            "limits.max_deviation: the feasible reference's or the guard's position-mode shaping); "
            "exit 2: malformed trajectory or profile. A vehicle mass ([vehicle] mass) more than "
            "1 g from a controller's model mass (ctrlMel.mass, ctrlLee.mass) is a warning on stderr, costed by "
            "simulating the trial with both."
        ),
    )
    p.add_argument("traj", metavar="TRAJ", help="bundled trial id (e.g. S2-T4) or a trajectory CSV file")
    p.add_argument("--profile", metavar="LAB.toml", default=None, help="lab profile (default: built-in defaults)")
    p.add_argument("--controller", choices=values(Controller), metavar="CONTROLLER", default=None,
                   help="compare the vehicle's mass with this controller's model mass only (default: every "
                        "controller; pid has none)")
    p.add_argument("--gains", metavar="GAINS.toml", default=None,
                   help="controller gains by the firmware's parameter names (ctrlMel.mass, ctrlLee.mass)")
    p.add_argument("--json", action="store_true", help="print a machine-readable report instead of the table")
    p.set_defaults(func=run)


def vehicle_envelope(profile: LabProfile) -> VehicleEnvelope:
    """Return the `VehicleEnvelope` of the profile's vehicle: Crazyflie 2.x with the ``[vehicle]`` overrides."""
    from firmware_model.crazyflie.params import crazyflie2
    from safety.envelope import VehicleEnvelope

    params = crazyflie2().with_overrides(profile.vehicle, where=f"{profile.source}: [vehicle]")
    name = "Crazyflie 2.x" + (" (overridden)" if any(k != "decks" for k in profile.vehicle) else "")
    return VehicleEnvelope(
        mass=params.mass, max_thrust=params.max_thrust, max_tilt_deg=params.max_tilt_deg, g=params.g, name=name,
        min_thrust=4.0 * params.thrust_min,
    )


def beyond_bandwidth(traj: Trajectory, profile: LabProfile) -> list[Attenuation]:
    """Return the stretches of ``traj`` (placed by ``profile``) the feasible reference flies smaller."""
    from hil.replay.bandwidth import attenuations
    from hil.replay.tracking import feasible_limits
    from safety.feasible import feasible_reference
    from safety.geofence import Geofence
    from safety.placement import place

    placed = place(traj, profile)
    target = Geofence.inner(profile).clamp_path(placed.pos)  # as the envelope check (the fence clamp is its own)
    lim = feasible_limits(profile)
    fp = feasible_reference(placed.t, target, profile, lim)
    return attenuations(placed.t, target, fp.pos, lim.max_accel)


def run(args: argparse.Namespace) -> int:
    """Run the check; print the table (or JSON); return 0, or raise SafetyRefusal (exit 3)."""
    import json

    from hil.batch.mass import mass_check
    from hil.inputs.gains import load_gains
    from safety.envelope import check
    from safety.profile import load_profile
    from trajectories import load_trajectory
    from trajectories.errors import SafetyRefusal

    profile = load_profile(args.profile)
    vehicle = vehicle_envelope(profile)
    gains = load_gains(args.gains)
    traj = load_trajectory(args.traj)
    report = check(traj, profile, vehicle)
    masses = [mass_check(traj, profile, c, gains.model_gains(c) if gains else {},
                         gains_source=gains.source if gains else None, simulate=not report.violations)
              for c in ([args.controller] if args.controller else values(Controller))]
    slow = beyond_bandwidth(traj, profile)
    if args.json:
        print(json.dumps(report.as_dict() | {"mass": [m.as_dict() for m in masses],
                                             "bandwidth": [a.as_dict() for a in slow]}, indent=2))
    else:
        print(report.format())
    sys.stdout.flush()
    for m in masses:
        if m.differs:
            print(m.warning(traj.id), file=sys.stderr)
    if not report.violations:
        for a in slow:
            print(a.message(traj.id), file=sys.stderr)
    if report.violations:
        raise SafetyRefusal(report.refusal_summary())
    return 0
