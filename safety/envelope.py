"""The safety-envelope check of one trajectory under one lab profile (`hil check`).

What is checked, on exactly what a session sends: the raw trajectory placed in
the lab (`safety.placement.place`, the position setpoints, as the paper
streamed them) with the smoothed kinematics (`trajectories.smoothing.smooth`,
the feedforward and the physical demand), run through the same `Guard` the
session uses.

Refusals (verdict ``refused``, exit 3), each named with time, value and limit:

- ``hover``: the vehicle's full thrust does not exceed its weight (T/W <= 1);

- ``fence``: a placed setpoint outside the fence minus the margin (one
  violation per excursion, at its worst sample);
- ``shaping``: the feasible reference (`safety.feasible`: the whole path
  reshaped, non-causally, to the speed, acceleration and jerk limits and the
  vehicle's thrust and tilt) is more than ``limits.max_deviation`` from the
  (fence-clamped) trajectory (one violation per stretch, at its worst
  sample). The causal guard's own shift is reported beside it (row "guard
  shaping (causal)"): it is the runtime last line, not what the flight plans.

Warnings (the verdict stays ``pass``), with the tracking consequence: peak
speed/acceleration above the limits (the guard shapes them), tilt and thrust
beyond the vehicle (`VehicleEnvelope`), accelerations downward beyond g,
frame rate outside 1..240 fps or not matching the samples, duration < 1 s.

`VehicleEnvelope` is built by the caller from `firmware_model.crazyflie.params` (safety
does not import firmware_model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from safety.feasible import feasible_reference, limits_for
from safety.geofence import Geofence
from safety.guard import Guard
from safety.placement import PlacedPath, place, place_smoothed
from safety.profile import LabProfile
from trajectories.smoothing import Smoothed, smooth
from trajectories.trajectory import Trajectory

MIN_FPS, MAX_FPS = 1.0, 240.0  # frames/s: outside, a file's fps is almost surely a unit mistake
MIN_DURATION_S = 1.0  # s: shorter than a single infant kick cycle is worth a warning
FPS_MISMATCH = 0.05  # relative: median sample spacing vs the declared fps


@dataclass(frozen=True)
class VehicleEnvelope:
    """What the vehicle can do (from `firmware_model.crazyflie.params`; built by the caller)."""

    mass: float  # kg
    max_thrust: float  # N, all motors at their cap
    max_tilt_deg: float  # deg, largest tilt at which full thrust still holds altitude
    g: float = 9.81  # m/s^2
    name: str = "vehicle"
    min_thrust: float = 0.0  # N, all motors at their floor (how fast the vehicle can fall with control)


@dataclass(frozen=True)
class Finding:
    """One violation or warning: what, when, how much, against which limit."""

    kind: str  # fence | shaping | hover | speed | accel | tilt | thrust | freefall | fps | duration
    message: str  # one line for humans
    t: float | None = None  # s, trajectory time of the worst sample (None: whole trajectory)
    value: float = math.nan  # in `unit`
    limit: float = math.nan  # in `unit`
    unit: str = ""

    def as_dict(self) -> dict[str, Any]:
        """Return the finding as JSON-ready mapping (NaN -> None)."""
        return {
            "kind": self.kind, "message": self.message, "t": self.t,
            "value": _num(self.value), "limit": _num(self.limit), "unit": self.unit,
        }


@dataclass(frozen=True)
class Row:
    """One line of the check table."""

    quantity: str
    value: str
    limit: str
    status: str  # ok | REFUSED | shaped | warning
    where: str = ""


@dataclass(frozen=True)
class CheckReport:
    """The result of `check`: verdict, named violations and warnings, the table, the raw figures."""

    trajectory: str
    profile: str
    verdict: str  # "pass" | "refused"
    violations: tuple[Finding, ...]
    warnings: tuple[Finding, ...]
    rows: tuple[Row, ...]
    figures: Mapping[str, Any] = field(default_factory=dict)  # numbers behind the rows (SI units)

    @property
    def exit_code(self) -> int:
        """Return 3 when refused, else 0 (CONTRACT.md exit codes)."""
        return 3 if self.violations else 0

    def as_dict(self) -> dict[str, Any]:
        """Return the report as a JSON-ready mapping."""
        return {
            "trajectory": self.trajectory,
            "profile": self.profile,
            "verdict": self.verdict,
            "exit_code": self.exit_code,
            "violations": [f.as_dict() for f in self.violations],
            "warnings": [f.as_dict() for f in self.warnings],
            "rows": [dict(quantity=r.quantity, value=r.value, limit=r.limit, status=r.status, where=r.where)
                     for r in self.rows],
            "figures": {k: _num(v) if isinstance(v, float) else v for k, v in self.figures.items()},
        }

    def format(self, max_listed: int = 10) -> str:
        """Return the human-readable table, the violations and the warnings."""
        head = ("quantity", "value", "limit", "status", "where")
        cells = [head] + [(r.quantity, r.value, r.limit, r.status, r.where) for r in self.rows]
        widths = [max(len(c[i]) for c in cells) for i in range(5)]
        lines = [f"check {self.trajectory} (profile: {self.profile})"]
        for c in cells:
            lines.append("  " + "  ".join(s.ljust(w) for s, w in zip(c, widths, strict=True)).rstrip())
        for label, items in (("violation", self.violations), ("warning", self.warnings)):
            for f in items[:max_listed]:
                lines.append(f"{label}: {f.message}")
            if len(items) > max_listed:
                lines.append(f"{label}: ... and {len(items) - max_listed} more (--json lists all)")
        n_w = len(self.warnings)
        if self.violations:
            lines.append(f"verdict: REFUSED ({len(self.violations)} violation(s), {n_w} warning(s))")
        else:
            lines.append(f"verdict: PASS ({n_w} warning(s))" if n_w else "verdict: PASS")
        return "\n".join(lines)

    def refusal_summary(self) -> str:
        """Return the one-line reason for the refusal (for the `error:` line)."""
        first = self.violations[0].message if self.violations else ""
        more = f" (+{len(self.violations) - 1} more)" if len(self.violations) > 1 else ""
        return f"{self.trajectory}: refused by the safety check: {first}{more}"


def check(traj: Trajectory, profile: LabProfile, vehicle: VehicleEnvelope,
          smoothed: Smoothed | None = None) -> CheckReport:
    """Return the envelope check of ``traj`` placed by ``profile``, against ``vehicle``.

    ``smoothed`` (a `trajectories.smoothing.Smoothed`) is computed when not given.
    """
    if smoothed is None:
        smoothed = smooth(traj)
    placed = place(traj, profile)
    kin = place_smoothed(smoothed, profile)
    violations: list[Finding] = []
    warnings: list[Finding] = []
    rows: list[Row] = []
    fig: dict[str, Any] = {"samples": placed.n, "duration_s": traj.duration, "fps": float(traj.fps)}

    _fence(profile, placed, violations, rows, fig)
    _shaping(profile, placed, kin, vehicle, violations, rows, fig)
    _limits(profile, placed, kin, warnings, rows, fig)
    _hover(vehicle, violations, rows, fig)
    _vehicle(vehicle, kin, warnings, rows, fig)
    _timing(traj, warnings, rows, fig)

    verdict = "refused" if violations else "pass"
    return CheckReport(traj.id, profile.source, verdict, tuple(violations), tuple(warnings), tuple(rows), fig)


# -- the parts -----------------------------------------------------------------------------------


def _fence(profile: LabProfile, placed: PlacedPath, violations: list[Finding], rows: list[Row], fig: dict) -> None:
    box = Geofence.inner(profile)
    d = box.distance_path(placed.pos)
    k = int(np.argmin(d))
    fig["fence_min_margin_m"] = float(d[k])
    fig["fence_min_margin_t"] = float(placed.t[k])
    m = profile.fence.margin
    for start, stop in _runs(d < 0.0):
        j = start + int(np.argmin(d[start:stop]))
        axis, value, limit, face = _face(box, placed.pos[j])
        span = f"outside from t={placed.t[start]:.2f} to {placed.t[stop - 1]:.2f} s"
        violations.append(Finding(
            "fence",
            f"fence: {axis} = {value:.3f} m at t={placed.t[j]:.2f} s is beyond {limit:.3f} m "
            f"(fence {face} {limit + (m if face == 'max' else -m):g} m, margin {m:g} m); {span}",
            float(placed.t[j]), value, limit, "m",
        ))
    axis, _, _, face = _face(box, placed.pos[k])
    rows.append(Row(
        "fence containment", f"{d[k]:+.3f} m to the nearest face", ">= 0 m inside fence-minus-margin",
        "REFUSED" if d[k] < 0 else "ok", f"t={placed.t[k]:.2f} s, {axis} {face}",
    ))


def _shaping(profile: LabProfile, placed: PlacedPath, kin: PlacedPath, vehicle: VehicleEnvelope,
             violations: list[Finding], rows: list[Row], fig: dict) -> None:
    guard = Guard(profile)
    out = guard.apply_path(placed.t, placed.pos, kin.vel, kin.acc)
    # the fence's own clamping is a fence violation: measure shaping against the clamped path
    target = guard.geofence.clamp_path(placed.pos)
    gdev = np.linalg.norm(out.pos - target, axis=1)
    kg = int(np.argmax(gdev))
    lim_v = limits_for(profile, vehicle.mass, vehicle.max_thrust, vehicle.max_tilt_deg, vehicle.min_thrust, vehicle.g)
    fp = feasible_reference(placed.t, target, profile, lim_v)
    dev = np.asarray(fp.deviation)
    k = int(np.argmax(dev))
    limit = profile.limits.max_deviation
    fig["shaping_max_m"] = float(dev[k])
    fig["shaping_max_t"] = float(placed.t[k])
    fig["guard_shaping_max_m"] = float(gdev[kg])
    fig["guard_shaping_max_t"] = float(placed.t[kg])
    fig["guard_clamped"] = out.stats.clamped
    fig["guard_breaches"] = out.stats.breaches
    fig["guard_accel_exceeded"] = out.stats.accel_exceeded
    feasible = (f"the feasible reference (speed {lim_v.max_speed:g} m/s, accel {lim_v.max_accel:g} m/s^2, "
                f"jerk {lim_v.max_jerk:g} m/s^3, tilt {lim_v.max_tilt_deg:.0f} deg, "
                f"down {lim_v.max_down_accel:.1f} m/s^2) is")
    violations += _shaping_findings(feasible, dev, placed.t, limit)
    rows.append(Row(
        "feasible reference", f"{dev[k]:.4f} m max deviation", f"<= {limit:g} m",
        "REFUSED" if dev[k] > limit else "ok", f"t={placed.t[k]:.2f} s",
    ))
    # position mode (fly's default) flies the guard's causal shaping, not the feasible reference: it is judged too
    violations += _shaping_findings("the guard's causal shaping (position mode, fly's default) moves a setpoint",
                                    gdev, placed.t, limit)
    rows.append(Row(
        "guard shaping (causal)", f"{gdev[kg]:.4f} m max ({out.stats.clamped} of {placed.n} setpoints changed)",
        f"<= {limit:g} m", "REFUSED" if gdev[kg] > limit else "ok", f"t={placed.t[kg]:.2f} s",
    ))


def _shaping_findings(what: str, dev: np.ndarray, t: np.ndarray, limit: float) -> list[Finding]:
    """Return one shaping violation per run of samples where ``dev`` (m) exceeds ``limit``, at its worst."""
    out = []
    for start, stop in _runs(dev > limit):
        j = start + int(np.argmax(dev[start:stop]))
        out.append(Finding(
            "shaping",
            f"shaping: {what} {dev[j]:.3f} m from the trajectory at t={t[j]:.2f} s (max_deviation {limit:g} m); "
            f"from t={t[start]:.2f} to {t[stop - 1]:.2f} s",
            float(t[j]), float(dev[j]), limit, "m",
        ))
    return out


def _limits(profile: LabProfile, placed: PlacedPath, kin: PlacedPath, warnings: list[Finding], rows: list[Row],
            fig: dict) -> None:
    lim = profile.limits
    assert kin.vel is not None and kin.acc is not None  # place_smoothed sets both
    dt = np.diff(placed.t)
    step_v = np.diff(placed.pos, axis=0) / dt[:, None]
    step_speed = np.linalg.norm(step_v, axis=1)
    step_acc = np.linalg.norm(np.diff(step_v, axis=0), axis=1) / dt[1:] if placed.n > 2 else np.zeros(1)
    speed = np.linalg.norm(kin.vel, axis=1)
    acc = np.linalg.norm(kin.acc, axis=1)
    for name, series, ts, limit, unit, key in (
        ("peak speed (smoothed)", speed, kin.t, lim.max_speed, "m/s", "speed"),
        ("peak accel (smoothed)", acc, kin.t, lim.max_accel, "m/s^2", "accel"),
        ("peak setpoint step speed", step_speed, placed.t[1:], lim.max_speed, "m/s", "step_speed"),
        ("peak setpoint step accel", step_acc, placed.t[1:-1] if placed.n > 2 else placed.t[:1], lim.max_accel, "m/s^2",
         "step_accel"),
    ):
        k = int(np.argmax(series))
        peak = float(series[k])
        fig[f"peak_{key}"] = peak
        fig[f"peak_{key}_t"] = float(ts[k])
        over = peak > limit
        rows.append(Row(name, f"{peak:.3f} {unit}", f"<= {limit:g} {unit}", "shaped" if over else "ok",
                        f"t={ts[k]:.2f} s"))
        if over and key in ("speed", "accel"):
            frac = float(np.mean(series > limit))
            warnings.append(Finding(
                key,
                f"{key}: the trajectory reaches {peak:.2f} {unit} at t={ts[k]:.2f} s, above limits.max_{key} {limit:g} "
                f"{unit} "
                f"({100 * frac:.1f}% of samples): the guard shapes those stretches, the flight will cut the fastest "
                "strokes short",
                float(ts[k]), peak, limit, unit,
            ))


def _hover(vehicle: VehicleEnvelope, violations: list[Finding], rows: list[Row], fig: dict) -> None:
    """Refuse a vehicle whose full thrust cannot even hold its own weight (T/W <= 1)."""
    weight = vehicle.mass * vehicle.g
    tw = vehicle.max_thrust / weight
    fig["thrust_to_weight"] = tw
    ok = tw > 1.0
    rows.append(Row("hover", f"T/W {tw:.2f} ({vehicle.max_thrust:.3f} N for {weight:.3f} N weight)", "> 1",
                    "ok" if ok else "REFUSED"))
    if not ok:
        violations.append(Finding(
            "hover",
            f"hover: {vehicle.name} has {vehicle.max_thrust:.3f} N of thrust for a weight of {weight:.3f} N "
            f"(T/W {tw:.2f} <= 1): it cannot take off",
            None, tw, 1.0, "",
        ))


def _vehicle(vehicle: VehicleEnvelope, kin: PlacedPath, warnings: list[Finding], rows: list[Row], fig: dict) -> None:
    a = kin.acc
    assert a is not None  # place_smoothed sets it
    axy = np.hypot(a[:, 0], a[:, 1])
    up = vehicle.g + a[:, 2]
    tilt = np.degrees(np.arctan2(axy, up))  # > 90 deg when the demand points below the horizon
    thrust = vehicle.mass * np.sqrt(axy * axy + up * up)
    kt, kf = int(np.argmax(tilt)), int(np.argmax(thrust))
    fig["peak_tilt_deg"], fig["peak_tilt_t"] = float(tilt[kt]), float(kin.t[kt])
    fig["peak_thrust_n"], fig["peak_thrust_t"] = float(thrust[kf]), float(kin.t[kf])
    fig["vehicle_max_tilt_deg"], fig["vehicle_max_thrust_n"] = vehicle.max_tilt_deg, vehicle.max_thrust
    tilt_over = tilt[kt] > vehicle.max_tilt_deg
    thrust_over = thrust[kf] > vehicle.max_thrust
    rows.append(Row("tilt needed", f"{tilt[kt]:.1f} deg", f"<= {vehicle.max_tilt_deg:.1f} deg ({vehicle.name})",
                    "warning" if tilt_over else "ok", f"t={kin.t[kt]:.2f} s"))
    rows.append(Row("thrust needed", f"{thrust[kf]:.3f} N (T/W {thrust[kf] / (vehicle.mass * vehicle.g):.2f})",
                    f"<= {vehicle.max_thrust:.3f} N ({vehicle.name})", "warning" if thrust_over else "ok",
                     f"t={kin.t[kf]:.2f} s"))
    if tilt_over:
        frac = float(np.mean(tilt > vehicle.max_tilt_deg))
        warnings.append(Finding(
            "tilt",
            f"tilt: needs {tilt[kt]:.1f} deg at t={kin.t[kt]:.2f} s, the vehicle holds altitude up to "
            f"{vehicle.max_tilt_deg:.1f} deg "
            f"({100 * frac:.1f}% of samples): expect x to lag and undershoot the fastest strokes",
            float(kin.t[kt]), float(tilt[kt]), vehicle.max_tilt_deg, "deg",
        ))
    if thrust_over:
        frac = float(np.mean(thrust > vehicle.max_thrust))
        warnings.append(Finding(
            "thrust",
            f"thrust: needs {thrust[kf]:.3f} N at t={kin.t[kf]:.2f} s, the vehicle has {vehicle.max_thrust:.3f} N "
            f"({100 * frac:.1f}% of samples): expect the motors to saturate and z to undershoot upward strokes",
            float(kin.t[kf]), float(thrust[kf]), vehicle.max_thrust, "N",
        ))
    kd = int(np.argmin(up))
    if up[kd] < 0.0:
        warnings.append(Finding(
            "freefall",
            f"freefall: accelerates downward at {-a[kd, 2]:.2f} m/s^2 at t={kin.t[kd]:.2f} s, beyond g {vehicle.g:g} "
            "m/s^2: "
            f"a quadrotor cannot push down; expect z to lag on downward strokes",
            float(kin.t[kd]), float(-a[kd, 2]), vehicle.g, "m/s^2",
        ))


def _timing(traj: Trajectory, warnings: list[Finding], rows: list[Row], fig: dict) -> None:
    fps = float(traj.fps)
    fps_ok = MIN_FPS <= fps <= MAX_FPS
    spacing = float(np.median(np.diff(traj.t)))
    rate = 1.0 / spacing if spacing > 0 else math.inf
    fig["sample_rate_hz"] = rate
    match = fps_ok and abs(rate - fps) <= FPS_MISMATCH * fps
    rows.append(Row("frame rate", f"{fps:g} fps (samples at {rate:.2f} Hz)", f"{MIN_FPS:g}..{MAX_FPS:g} fps",
                    "ok" if match else "warning"))
    if not fps_ok:
        warnings.append(Finding("fps",
                                f"fps: {fps:g} fps is outside {MIN_FPS:g}..{MAX_FPS:g}: check the file's fps header",
                                None, fps, MAX_FPS if fps > MAX_FPS else MIN_FPS, "fps"))
    elif not match:
        warnings.append(Finding("fps", f"fps: the header says {fps:g} fps but samples come at {rate:.2f} Hz: "
                                f"setpoints follow the samples' times", None, rate, fps, "Hz"))
    ok = traj.duration >= MIN_DURATION_S
    rows.append(Row("duration", f"{traj.duration:.2f} s ({traj.n} samples)", f">= {MIN_DURATION_S:g} s",
                    "ok" if ok else "warning"))
    if not ok:
        warnings.append(Finding("duration", f"duration: {traj.duration:.2f} s is shorter than {MIN_DURATION_S:g} s: "
                                f"hardly a kick; the flight will be mostly take-off and landing", None,
                                traj.duration, MIN_DURATION_S, "s"))


# -- helpers -------------------------------------------------------------------------------------


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Return [start, stop) index pairs of the True stretches of ``mask``."""
    m = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    edges = np.flatnonzero(m[1:] != m[:-1])
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _face(box: Geofence, p: np.ndarray) -> tuple[str, float, float, str]:
    """Return (axis, value, limit, "min"|"max") of the face of ``box`` nearest to (or furthest beyond) ``p``."""
    best = ("x", float(p[0]), box.lo[0], "min")
    best_d = math.inf
    for i, axis in enumerate("xyz"):
        for limit, d, face in ((box.lo[i], p[i] - box.lo[i], "min"), (box.hi[i], box.hi[i] - p[i], "max")):
            if d < best_d:
                best_d, best = d, (axis, float(p[i]), float(limit), face)
    return best


def _num(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else v
