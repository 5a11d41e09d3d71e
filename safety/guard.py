"""The setpoint guard: the only road from a trajectory to a vehicle.

Every setpoint a session sends (in-process `hil simulate` or MAVLink
`hil fly`) goes through one `Guard`. For each setpoint, in this order:

1. **Refuse non-finite values** (`SafetyRefusal` naming the setpoint index,
   time and field). Nothing is clamped into shape from a NaN.
2. **Fence.** The requested position is clamped into the fence minus the
   margin (`Geofence.inner`); a setpoint that arrived outside it is a *breach*.
3. **Shape speed and acceleration** against the previous *output*. On
   track (or within ``SNAP_M`` of it), going straight to the clamped target
   is taken bit for bit when the implied velocity (step / dt) is within
   ``max_speed`` and its change within ``max_accel * dt``: a feasible
   trajectory passes unchanged. Behind the target, the guard follows the
   target's own velocity plus a correction towards it that closes the gap
   with time constant ``CATCHUP_TAU_S`` and is never faster than the speed
   from which ``max_accel`` can still stop in the remaining distance (so a
   jump is approached without overshoot). Then the velocity change is
   limited to ``max_accel * dt`` and the speed to ``max_speed``. A causal
   limiter cannot foresee a target's own reversals beyond ``max_accel``;
   `hil check` reports how far the shaping moves the setpoints.
4. **Fence again.** The shaped point is clamped into the same box.

Guarantees (property-tested in tests/test_safety_guard.py): every output is
inside the fence minus the margin, and every step between consecutive
outputs implies a speed <= ``max_speed``. The reason: the velocity is
projected onto the speed ball (which keeps it within ``max_accel*dt`` of the
previous velocity: projecting onto a convex set containing the previous
velocity does not move it further away), and clamping onto the box, which
contains the previous output, never lengthens the step. The acceleration
limit is best effort in one case only: when braking against a fence face
the final clamp can stop the setpoint faster than ``max_accel`` allows; such
setpoints are counted in ``GuardStats.accel_exceeded``.

Feedforward velocity and acceleration (when given) are clipped to
``max_speed`` / ``max_accel`` (by norm) and zeroed on every axis where the
fence clamped the position, so the vehicle is never pushed into a face.

The first setpoint after construction or `Guard.reset` has no predecessor:
it is only clamped, with zero velocity assumed. The session brings the
vehicle there (takeoff, go-to) before it starts streaming.

The shaping runs in plain float math: one setpoint per video frame, and
`apply_path` calls the very same step function per row, so its results are
identical to per-row `apply` by construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from safety.geofence import Geofence
from safety.profile import LabProfile
from trajectories.errors import SafetyRefusal

Vec3 = tuple[float, float, float]

_REL = 1e-9  # relative tolerance when testing whether a limit was kept (floating-point rounding)
# Behind the target, the guard closes the gap with this time constant (s), never faster than
# max_accel can still stop in it. Chasing at the braking limit alone (time-optimal) rings on
# the infant kicks' reversals, which are sharper than max_accel and which a causal guard cannot
# foresee; spreading the correction over about one kick stroke (0.2-0.6 s) does not. Chosen with
# `python -m bench guard` (bundled trials, a 3 Hz / 5 cm sine, a step): time-optimal shifts
# S5-T2 by 87 mm and S7-T2 by 65 mm, 0.3 s by 26 and 15 mm; 0.5 s gains little more and
# settles a 0.3 m step in 2.8 s instead of 1.7 s.
CATCHUP_TAU_S = 0.3
SNAP_M = 0.001  # m: within this of the target, the guard goes straight back to it (when feasible)


@dataclass(frozen=True)
class GuardedSetpoint:
    """A setpoint that passed the safety guard: the only type vehicles accept.

    Made only by `Guard.apply` (or `GuardedPath.setpoint`): calling the
    constructor (or `dataclasses.replace`) raises TypeError, so no code path
    can hand a vehicle an unchecked or edited setpoint by accident. Lab
    frame, z up.
    """

    t: float  # s, the time the setpoint was applied at
    pos: Vec3  # m, inside the fence minus the margin
    vel: Vec3 | None  # m/s feedforward, norm <= max_speed, 0 on fence-clamped axes; None = none
    acc: Vec3 | None  # m/s^2 feedforward, norm <= max_accel, 0 on fence-clamped axes; None = none
    yaw: float  # rad, z-up yaw (from x towards y)
    clamped: bool  # True when the guard changed anything of this setpoint

    def __post_init__(self) -> None:
        raise TypeError("GuardedSetpoint is made only by safety.guard.Guard (use Guard(profile).apply)")


def _issue(t: float, pos: Vec3, vel: Vec3 | None, acc: Vec3 | None, yaw: float, clamped: bool) -> GuardedSetpoint:
    """Return a GuardedSetpoint without its refusing constructor (this module's privilege)."""
    sp = object.__new__(GuardedSetpoint)
    for name, value in (("t", t), ("pos", pos), ("vel", vel), ("acc", acc), ("yaw", yaw), ("clamped", clamped)):
        object.__setattr__(sp, name, value)
    return sp


@dataclass(frozen=True)
class GuardStats:
    """What a guard changed so far (metrics.json ``safety``)."""

    clamped: int = 0  # setpoints the guard changed (position, velocity or acceleration)
    breaches: int = 0  # setpoints that arrived outside the fence minus the margin
    accel_exceeded: int = 0  # steps where a fence face stopped the setpoint harder than max_accel
    max_shift_m: float = 0.0  # m, largest distance between a requested and a sent position


@dataclass(frozen=True, eq=False)
class GuardedPath:
    """A whole path through the guard: read-only arrays, row k as `Guard.apply` gives it.

    Made only by `Guard.apply_path` (the constructor raises TypeError, as for `GuardedSetpoint`).
    """

    t: np.ndarray  # (N,) s
    pos: np.ndarray  # (N, 3) m
    vel: np.ndarray | None  # (N, 3) m/s, None when no feedforward was given
    acc: np.ndarray | None  # (N, 3) m/s^2, idem
    clamped: np.ndarray  # (N,) bool: row changed by the guard
    breach: np.ndarray  # (N,) bool: row arrived outside the fence minus the margin
    stats: GuardStats  # the guard's totals after this path

    def __post_init__(self) -> None:
        raise TypeError("GuardedPath is made only by safety.guard.Guard (use Guard(profile).apply_path)")

    @property
    def n(self) -> int:
        """Number of setpoints."""
        return int(self.t.shape[0])

    def setpoint(self, k: int, yaw: float = 0.0) -> GuardedSetpoint:
        """Return row ``k`` as the `GuardedSetpoint` a vehicle accepts."""
        vel = None if self.vel is None else tuple(float(v) for v in self.vel[k])
        acc = None if self.acc is None else tuple(float(v) for v in self.acc[k])
        return _issue(float(self.t[k]), tuple(float(v) for v in self.pos[k]), vel, acc, float(yaw), bool(self.clamped[k]))


def _brake_speed(d: float, amax: float, dt: float) -> float:
    """Return the speed (m/s) from which steps slowing by ``amax*dt`` each stop within ``d`` (m).

    Speeds n*a*dt, (n-1)*a*dt, ... cover a*dt^2*n(n+1)/2; solved for n.
    """
    adt = amax * dt
    return adt * (math.sqrt(0.25 + 2.0 * d / (adt * dt)) - 0.5)


def _clip_norm(v: Sequence[float], limit: float) -> Vec3:
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if n <= limit:
        return (v[0], v[1], v[2])
    f = limit / n
    return (v[0] * f, v[1] * f, v[2] * f)


class Guard:
    """Fence clamp and speed/acceleration shaping between a trajectory and a vehicle (stateful).

    Parameters
    ----------
    profile
        The lab profile: ``fence`` (box and margin) and ``limits``
        (``max_speed`` m/s, ``max_accel`` m/s^2).
    """

    def __init__(self, profile: LabProfile) -> None:
        self.profile = profile
        self.geofence = Geofence.inner(profile)
        self._lo = self.geofence.lo
        self._hi = self.geofence.hi
        self._vmax = profile.limits.max_speed
        self._amax = profile.limits.max_accel
        self.reset()

    def reset(self) -> None:
        """Forget the previous output and the counts: the next setpoint starts a new run."""
        # (t, out x, y, z, out velocity x, y, z, previous target x, y, z)
        self._state: tuple[float, ...] | None = None
        self._index = 0
        self._clamped = 0
        self._breaches = 0
        self._accel_exceeded = 0
        self._max_shift = 0.0

    @property
    def stats(self) -> GuardStats:
        """Return the counts since construction or the last `reset`."""
        return GuardStats(self._clamped, self._breaches, self._accel_exceeded, self._max_shift)

    # -- the one step ------------------------------------------------------------------------

    def _step(
        self, t: float, px: float, py: float, pz: float, vel: Sequence[float] | None, acc: Sequence[float] | None
    ) -> tuple[Vec3, Vec3 | None, Vec3 | None, bool, bool]:
        """Advance one setpoint; return (pos, vel, acc, clamped, breach). Inputs are finite."""
        lo, hi = self._lo, self._hi
        tx = lo[0] if px < lo[0] else (hi[0] if px > hi[0] else px)
        ty = lo[1] if py < lo[1] else (hi[1] if py > hi[1] else py)
        tz = lo[2] if pz < lo[2] else (hi[2] if pz > hi[2] else pz)
        fx, fy, fz = tx != px, ty != py, tz != pz
        breach = fx or fy or fz
        s = self._state
        if s is None:
            nx, ny, nz = tx, ty, tz
            wx = wy = wz = 0.0
        else:
            st, ox, oy, oz, ux, uy, uz, qx, qy, qz = s
            dt = t - st
            if not dt > 0.0:
                raise SafetyRefusal(
                    f"setpoint {self._index} (t={t:.6f} s): t: must increase, previous setpoint was at t={st:.6f} s"
                )
            vmax, amax = self._vmax, self._amax
            adt = amax * dt
            # the error left from the previous step: closed with CATCHUP_TAU_S, and never faster
            # than max_accel could still stop within it
            rx, ry, rz = qx - ox, qy - oy, qz - oz
            en = math.sqrt(rx * rx + ry * ry + rz * rz)
            full = True
            if en > 0.0:
                cap = _brake_speed(en, amax, dt)
                if en > SNAP_M and CATCHUP_TAU_S > 0.0:
                    cap = min(cap, en / CATCHUP_TAU_S)
                full = en <= cap * dt
            if full:
                # straight to the target: taken bit for bit when within the limits
                vx, vy, vz = (tx - ox) / dt, (ty - oy) / dt, (tz - oz) / dt
                dx, dy, dz = vx - ux, vy - uy, vz - uz
                feasible = vx * vx + vy * vy + vz * vz <= vmax * vmax and dx * dx + dy * dy + dz * dz <= adt * adt
            else:
                # behind the target: follow its velocity plus the stoppable correction
                k = cap / en
                vx, vy, vz = (tx - qx) / dt + rx * k, (ty - qy) / dt + ry * k, (tz - qz) / dt + rz * k
                feasible = False
            if feasible:
                nx, ny, nz = tx, ty, tz
                wx, wy, wz = vx, vy, vz
            else:
                dx, dy, dz = vx - ux, vy - uy, vz - uz
                dn = math.sqrt(dx * dx + dy * dy + dz * dz)
                if dn > adt:
                    f = adt / dn
                    vx, vy, vz = ux + dx * f, uy + dy * f, uz + dz * f
                sn = math.sqrt(vx * vx + vy * vy + vz * vz)
                if sn > vmax:
                    f = vmax / sn
                    vx, vy, vz = vx * f, vy * f, vz * f
                nx, ny, nz = ox + vx * dt, oy + vy * dt, oz + vz * dt
                cx = lo[0] if nx < lo[0] else (hi[0] if nx > hi[0] else nx)
                cy = lo[1] if ny < lo[1] else (hi[1] if ny > hi[1] else ny)
                cz = lo[2] if nz < lo[2] else (hi[2] if nz > hi[2] else nz)
                if cx != nx or cy != ny or cz != nz:
                    fx, fy, fz = fx or cx != nx, fy or cy != ny, fz or cz != nz
                    nx, ny, nz = cx, cy, cz
                    gx, gy, gz = (nx - ox) / dt - ux, (ny - oy) / dt - uy, (nz - oz) / dt - uz
                    if gx * gx + gy * gy + gz * gz > adt * adt * (1.0 + _REL):
                        self._accel_exceeded += 1
                wx, wy, wz = (nx - ox) / dt, (ny - oy) / dt, (nz - oz) / dt
        self._state = (t, nx, ny, nz, wx, wy, wz, tx, ty, tz)
        out_vel, out_acc, ff_changed = self._feedforward(vel, acc, (fx, fy, fz))
        changed = nx != px or ny != py or nz != pz or ff_changed
        if changed:
            self._clamped += 1
            shift = math.sqrt((nx - px) ** 2 + (ny - py) ** 2 + (nz - pz) ** 2)
            if shift > self._max_shift:
                self._max_shift = shift
        if breach:
            self._breaches += 1
        self._index += 1
        return (nx, ny, nz), out_vel, out_acc, changed, breach

    def _feedforward(self, vel, acc, fenced: tuple[bool, bool, bool]) -> tuple[Vec3 | None, Vec3 | None, bool]:
        """Return (vel, acc, changed): zeroed on fence-clamped axes first (the norm clip then spares the free ones)."""
        fx, fy, fz = fenced
        v = None if vel is None else _clip_norm((0.0 if fx else vel[0], 0.0 if fy else vel[1], 0.0 if fz else vel[2]), self._vmax)
        a = None if acc is None else _clip_norm((0.0 if fx else acc[0], 0.0 if fy else acc[1], 0.0 if fz else acc[2]), self._amax)
        changed = (v is not None and v != (vel[0], vel[1], vel[2])) or (a is not None and a != (acc[0], acc[1], acc[2]))
        return v, a, changed

    # -- public entry points -----------------------------------------------------------------

    def _refuse_nonfinite(self, index: int, t: float, fields: Sequence[tuple[str, Sequence[float] | None]]) -> None:
        if not math.isfinite(t):
            raise SafetyRefusal(f"setpoint {index}: t is {t}: refused (non-finite)")
        for name, values in fields:
            if values is None:
                continue
            for axis, v in zip("xyz", values):
                if not math.isfinite(v):
                    label = name if name == "yaw" else f"{name}.{axis}"
                    raise SafetyRefusal(f"setpoint {index} (t={t:.6f} s): {label} is {v}: refused (non-finite)")

    def apply(
        self,
        t: float,
        pos: Sequence[float],
        vel: Sequence[float] | None = None,
        acc: Sequence[float] | None = None,
        yaw: float = 0.0,
    ) -> GuardedSetpoint:
        """Return the guarded setpoint for a requested one (lab frame, m, m/s, m/s^2, rad).

        Raises
        ------
        SafetyRefusal
            A non-finite value (naming the setpoint index, time and field), or
            a time not after the previous setpoint's.
        """
        t = float(t)
        p = (float(pos[0]), float(pos[1]), float(pos[2]))
        v = None if vel is None else (float(vel[0]), float(vel[1]), float(vel[2]))
        a = None if acc is None else (float(acc[0]), float(acc[1]), float(acc[2]))
        yaw = float(yaw)
        self._refuse_nonfinite(self._index, t, (("pos", p), ("vel", v), ("acc", a), ("yaw", (yaw,))))
        out, ov, oa, changed, _ = self._step(t, p[0], p[1], p[2], v, a)
        return _issue(t, out, ov, oa, yaw, changed)

    def apply_path(
        self, t: np.ndarray, pos: np.ndarray, vel: np.ndarray | None = None, acc: np.ndarray | None = None
    ) -> GuardedPath:
        """Return a whole path through the guard; identical to calling `apply` on each row.

        Non-finite values are refused before anything is shaped (the guard's
        state is untouched then), with the message per-row `apply` would give.

        Parameters
        ----------
        t : (N,) s.  pos : (N, 3) m.  vel : (N, 3) m/s or None.  acc : (N, 3) m/s^2 or None.
        """
        t = np.asarray(t, dtype=np.float64)
        pos = np.asarray(pos, dtype=np.float64)
        n = t.shape[0]
        arrays = {"pos": pos, "vel": vel, "acc": acc}
        for name, arr in list(arrays.items()):
            if arr is not None:
                arr = np.asarray(arr, dtype=np.float64)
                if arr.shape != (n, 3):
                    raise ValueError(f"{name} must have shape ({n}, 3), not {arr.shape}")
                arrays[name] = arr
        finite = np.isfinite(t)
        for arr in arrays.values():
            if arr is not None:
                finite &= np.isfinite(arr).all(axis=1)
        if not finite.all():
            k = int(np.argmin(finite))
            self._refuse_nonfinite(
                self._index + k, float(t[k]), [(nm, None if a is None else a[k].tolist()) for nm, a in arrays.items()]
            )

        if n:
            prev_t = self._state[0] if self._state is not None else -math.inf
            steps = np.diff(np.concatenate(([prev_t], t)))
            if not (steps > 0.0).all():
                k = int(np.argmin(steps > 0.0))
                before = float(t[k - 1]) if k > 0 else prev_t
                raise SafetyRefusal(
                    f"setpoint {self._index + k} (t={t[k]:.6f} s): t: must increase, previous setpoint was at t={before:.6f} s"
                )

        tl = t.tolist()
        pl = arrays["pos"].tolist()
        vl = arrays["vel"].tolist() if arrays["vel"] is not None else None
        al = arrays["acc"].tolist() if arrays["acc"] is not None else None
        out_p, out_v, out_a = [], [], []
        clamped = np.zeros(n, dtype=bool)
        breach = np.zeros(n, dtype=bool)
        step = self._step
        for k in range(n):
            p = pl[k]
            o, ov, oa, changed, br = step(tl[k], p[0], p[1], p[2], None if vl is None else vl[k], None if al is None else al[k])
            out_p.append(o)
            out_v.append(ov)
            out_a.append(oa)
            clamped[k] = changed
            breach[k] = br
        path = object.__new__(GuardedPath)
        fields = dict(
            t=_frozen(t),
            pos=_frozen(np.array(out_p, dtype=np.float64).reshape(n, 3)),
            vel=None if vl is None else _frozen(np.array(out_v, dtype=np.float64).reshape(n, 3)),
            acc=None if al is None else _frozen(np.array(out_a, dtype=np.float64).reshape(n, 3)),
            clamped=_frozen(clamped),
            breach=_frozen(breach),
            stats=self.stats,
        )
        for name, value in fields.items():
            object.__setattr__(path, name, value)
        return path


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, copy=True)
    arr.setflags(write=False)
    return arr
