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
import sys
from typing import Sequence

import numpy as np

from safety.geofence import Geofence
from safety.guarded import GuardedPath, GuardedSetpoint, GuardStats, _frozen, _issue
from safety.profile import LabProfile, Vec3, validate_profile
from trajectories.errors import SafetyRefusal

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
# s: a setpoint sooner than this after the last step taken repeats that step instead of moving
# (1 MHz: a thousand times the vehicle's loop); without it a 5e-324 s step divided into NaN.
MIN_STEP_S = 1e-6
MAX_STEP_S = 3600.0  # s: longer gaps shape as this one (any position is reachable); keeps dt*amax finite


def _brake_speed(d: float, amax: float, dt: float) -> float:
    """Return the speed (m/s) from which steps slowing by ``amax*dt`` each stop within ``d`` (m).

    Speeds n*a*dt, (n-1)*a*dt, ... cover a*dt^2*n(n+1)/2; solved for n.
    """
    adt = amax * dt
    return adt * (math.sqrt(0.25 + 2.0 * d / (adt * dt)) - 0.5)


def _clip_norm(v: Sequence[float], limit: float) -> Vec3:
    """Return ``v`` scaled down to norm ``limit`` when longer; finite for any finite ``v`` (no overflow)."""
    n = math.hypot(v[0], v[1], v[2])
    if n <= limit:
        return (v[0], v[1], v[2])
    if n == math.inf:  # components near 1e308: scale them first so the norm is finite
        m = max(abs(v[0]), abs(v[1]), abs(v[2]))
        v = (v[0] / m, v[1] / m, v[2] / m)
        n = math.hypot(v[0], v[1], v[2])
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
        self.profile = validate_profile(profile)  # bounded numbers keep every step's arithmetic finite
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
        self._state_vel: Vec3 = (0.0, 0.0, 0.0)  # m/s, set by `_shape` for the state it returns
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
        """Advance one setpoint; return (pos, vel, acc, clamped, breach). Inputs are finite, of any size."""
        lo, hi = self._lo, self._hi
        tx = lo[0] if px < lo[0] else (hi[0] if px > hi[0] else px)
        ty = lo[1] if py < lo[1] else (hi[1] if py > hi[1] else py)
        tz = lo[2] if pz < lo[2] else (hi[2] if pz > hi[2] else pz)
        fx, fy, fz = tx != px, ty != py, tz != pz
        breach = fx or fy or fz
        s = self._state
        held = False
        if s is None:
            nx, ny, nz = tx, ty, tz
            self._state = (t, nx, ny, nz, 0.0, 0.0, 0.0, tx, ty, tz)
        else:
            dt = t - s[0]
            if not dt > 0.0:
                raise SafetyRefusal(
                    f"setpoint {self._index} (t={t:.6f} s): t: must increase, previous setpoint was at t={s[0]:.6f} s"
                )
            if dt < MIN_STEP_S:
                # too soon after the last step to move at all: repeat it (finite, and no division
                # by a subnormal interval); the next setpoint is measured from the last step taken
                nx, ny, nz = s[1], s[2], s[3]
                held = True
            else:
                nx, ny, nz, cx, cy, cz = self._shape(s, min(dt, MAX_STEP_S), tx, ty, tz)
                fx, fy, fz = fx or cx, fy or cy, fz or cz
                self._state = (t, nx, ny, nz, *self._state_vel, tx, ty, tz)

        # zero the fence-clamped (or held) axes first, so the clip by norm leaves the free axes as large as allowed
        out_vel, out_acc, ff_changed = self._feedforward(vel, acc, (fx or held, fy or held, fz or held))
        changed = held or nx != px or ny != py or nz != pz or ff_changed
        if changed:
            self._clamped += 1
            # hypot does not overflow where squaring 1e200 would; a shift beyond float range is "the largest"
            shift = min(math.hypot(nx - px, ny - py, nz - pz), sys.float_info.max)
            if shift > self._max_shift:
                self._max_shift = shift
        if breach:
            self._breaches += 1
        self._index += 1
        return (nx, ny, nz), out_vel, out_acc, changed, breach

    def _shape(self, s: tuple[float, ...], dt: float, tx: float, ty: float, tz: float
               ) -> tuple[float, float, float, bool, bool, bool]:
        """Return the shaped position towards the fenced target and which axes the final clamp moved.

        ``s`` is the previous state, ``dt`` (s) within MIN_STEP_S..MAX_STEP_S; leaves the implied
        velocity in ``self._state_vel``. Every quantity stays finite: positions are inside the
        (bounded) fence and dt is bounded below.
        """
        lo, hi = self._lo, self._hi
        _, ox, oy, oz, ux, uy, uz, qx, qy, qz = s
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
            if vx * vx + vy * vy + vz * vz <= vmax * vmax and dx * dx + dy * dy + dz * dz <= adt * adt:
                self._state_vel = (vx, vy, vz)
                return tx, ty, tz, False, False, False
        else:
            # behind the target: follow its velocity plus the stoppable correction
            k = cap / en
            vx, vy, vz = (tx - qx) / dt + rx * k, (ty - qy) / dt + ry * k, (tz - qz) / dt + rz * k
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
        moved = (cx != nx, cy != ny, cz != nz)
        if any(moved):
            gx, gy, gz = (cx - ox) / dt - ux, (cy - oy) / dt - uy, (cz - oz) / dt - uz
            if gx * gx + gy * gy + gz * gz > adt * adt * (1.0 + _REL):
                self._accel_exceeded += 1
        self._state_vel = ((cx - ox) / dt, (cy - oy) / dt, (cz - oz) / dt)
        return cx, cy, cz, moved[0], moved[1], moved[2]

    def _feedforward(self, vel: Sequence[float] | None, acc: Sequence[float] | None, fenced: tuple[bool, bool, bool]
                     ) -> tuple[Vec3 | None, Vec3 | None, bool]:
        """Return (vel, acc, changed): zeroed on fence-clamped axes first (the norm clip then spares the free ones)."""
        fx, fy, fz = fenced
        v = None if vel is None else _clip_norm((0.0 if fx else vel[0], 0.0 if fy else vel[1], 0.0 if fz else vel[2]),
                                                self._vmax)
        a = None if acc is None else _clip_norm((0.0 if fx else acc[0], 0.0 if fy else acc[1], 0.0 if fz else acc[2]),
                                                self._amax)
        changed = ((v is not None and vel is not None and v != (vel[0], vel[1], vel[2]))
                   or (a is not None and acc is not None and a != (acc[0], acc[1], acc[2])))
        return v, a, changed

    # -- public entry points -----------------------------------------------------------------

    def _refuse_nonfinite(self, index: int, t: float, fields: Sequence[tuple[str, Sequence[float] | None]]) -> None:
        if not math.isfinite(t):
            raise SafetyRefusal(f"setpoint {index}: t is {t}: refused (non-finite)")
        for name, values in fields:
            if values is None:
                continue
            for axis, v in zip("xyz", values, strict=False):  # yaw has one value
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
                    f"setpoint {self._index + k} (t={t[k]:.6f} s): t: must increase, previous setpoint was at "
                    f"t={before:.6f} s"
                )

        tl = t.tolist()
        pl = pos.tolist()
        vl = arrays["vel"].tolist() if arrays["vel"] is not None else None
        al = arrays["acc"].tolist() if arrays["acc"] is not None else None
        out_p, out_v, out_a = [], [], []
        clamped = np.zeros(n, dtype=bool)
        breach = np.zeros(n, dtype=bool)
        step = self._step
        for k in range(n):
            p = pl[k]
            o, ov, oa, changed, br = step(tl[k], p[0], p[1], p[2], None if vl is None else vl[k],
                                          None if al is None else al[k])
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
