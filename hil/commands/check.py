"""`hil check TRAJ [--profile LAB.toml] [--json]`: the safety-envelope check before anything flies.

Exit 0 when the trajectory may fly (warnings allowed), 3 when the safety
check refuses it (each violation named with time, value and limit), 2 for a
malformed trajectory or profile.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from safety.envelope import VehicleEnvelope
    from safety.profile import LabProfile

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
            "limits.max_deviation); exit 2: malformed trajectory or profile."
        ),
    )
    p.add_argument("traj", metavar="TRAJ", help="bundled trial id (e.g. S2-T4) or a trajectory CSV file")
    p.add_argument("--profile", metavar="LAB.toml", default=None, help="lab profile (default: built-in defaults)")
    p.add_argument("--json", action="store_true", help="print a machine-readable report instead of the table")
    p.set_defaults(func=run)


def vehicle_envelope(profile: LabProfile) -> VehicleEnvelope:
    """Return the `VehicleEnvelope` of the profile's vehicle: Crazyflie 2.x with the ``[vehicle]`` overrides."""
    from firmware_model.crazyflie.params import crazyflie2
    from safety.envelope import VehicleEnvelope

    params = crazyflie2().with_overrides(profile.vehicle, where=f"{profile.source}: [vehicle]")
    name = "Crazyflie 2.x" + (" (overridden)" if profile.vehicle else "")
    return VehicleEnvelope(
        mass=params.mass, max_thrust=params.max_thrust, max_tilt_deg=params.max_tilt_deg, g=params.g, name=name,
        min_thrust=4.0 * params.thrust_min,
    )


def run(args: argparse.Namespace) -> int:
    """Run the check; print the table (or JSON); return 0, or raise SafetyRefusal (exit 3)."""
    import json

    from safety.envelope import check
    from safety.profile import load_profile
    from trajectories import load_trajectory
    from trajectories.errors import SafetyRefusal

    profile = load_profile(args.profile)
    vehicle = vehicle_envelope(profile)
    traj = load_trajectory(args.traj)
    report = check(traj, profile, vehicle)
    if args.json:
        print(json.dumps(report.as_dict(), indent=2))
    else:
        print(report.format())
    if report.violations:
        raise SafetyRefusal(report.refusal_summary())
    return 0
