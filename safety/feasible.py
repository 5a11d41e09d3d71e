"""The feasible reference: the whole placed path reshaped, non-causally, to what the vehicle can fly.

A replay knows its whole future, so the path the vehicle is asked to fly can be
planned once, before take-off, instead of being clipped setpoint by setpoint
(`safety.guard`, the causal last line, which stays in place at runtime).

Method: one convex quadratic programme over the whole path, solved by OSQP
(sparse ADMM). Variables are the lab positions p_k (x and z; y is constant by
placement of a planar trajectory) on the trajectory's own time grid; velocity, acceleration and jerk
are first, second and third finite differences of p. The objective is the
least squared deviation from the (fence-clamped) ankle path, plus a small jerk
penalty that keeps pixel noise out of the feedforward acceleration::

    minimise   sum_k |p_k - r_k|^2  +  JERK_WEIGHT * sum_k h^2 |j_k|^2 / JERK_SCALE^2

    subject to |v_k| <= max_speed, |a_k| <= max_accel   (norms, 16-facet inscribed polygons)
               |j_k| <= max_jerk per axis
               |a_x| <= tan(max_tilt) (g + a_z)          (the thrust vector's tilt)
               |(a_x, g + a_z)| <= max_thrust / mass     (the motors' cap, polygon)
               a_z >= -max_down_accel                    (never more downward than the vehicle can give)
               p_k inside the fence minus the margin
               rest before the first sample (p_-1 = p_-2 = p_0 = r_0) and after the last

Why a QP and not a forward-backward pass: the limits couple the axes (speed and
acceleration are norms, tilt couples x with z) and the objective is the
deviation itself; a forward-backward pass (time-optimal speed profiling)
enforces per-axis bounds but does not minimise the deviation, and
hil check's measure is exactly that deviation. The problem is banded (every
constraint touches <= 4 consecutive samples), so OSQP's sparse LDL
factorisation is linear in the path length: S8-T1 (4896 frames) solves in a
few seconds. Polygons are inscribed, so a polygon-feasible path also keeps the
true norms. Speed and acceleration are the profile's limits exactly (what
the guard enforces and `hil check` judges); the vehicle's jerk, tilt and
thrust are taken with ``LIMIT_MARGIN`` for model error.

A 3D trajectory (lab y not constant) gets the same programme on x, y and z, with
the norms as exact second-order cones instead of polygons (Clarabel's
``SecondOrderConeT``): |v| and |a| in 3D, the thrust |(a_x, a_y, g + a_z)|, the
tilt |(a_x, a_y)| <= tan(max_tilt) (g + a_z), jerk per axis, the fence on all
three axes. A planar trajectory keeps the polygon programme, bit for bit.

`FeasibleLimits` takes the vehicle numbers as plain values (mass, thrust, tilt,
min thrust): safety does not import firmware_model; the caller builds it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from safety.profile import LabProfile
from trajectories.errors import SafetyRefusal

LIMIT_MARGIN = 0.9  # fraction of the vehicle's jerk, tilt and thrust the plan may use (model error headroom)
DOWN_MARGIN = 0.5  # fraction of the vehicle's free-fall acceleration (g - min thrust / m) a plan may ask for
DEFAULT_MAX_JERK = 120.0  # m/s^3, per axis: the emulated attitude loop reaches a tilt in ~0.15 s
HOVER_FLOOR = 1.05  # the plan's thrust limit is at least this times g, so it always has a hover
FACETS = 16  # sides of the polygons that stand in for the speed, acceleration and thrust discs
JERK_WEIGHT = 1e-4  # weight of the jerk penalty relative to the deviation (m^2 per (normalised jerk)^2)
JERK_SCALE = 100.0  # m/s^3: jerk normalisation of the penalty
PAD_S = 0.5  # s of rest planned after the last sample (the vehicle holds the last setpoint)
EPS = 1e-5  # OSQP tolerance


@dataclass(frozen=True)
class FeasibleLimits:
    """What the plan may ask of the vehicle (SI units); build with `limits_for`."""

    max_speed: float  # m/s, norm
    max_accel: float  # m/s^2, norm
    max_jerk: float  # m/s^3, per axis
    max_tilt_deg: float  # deg, thrust-vector tilt from vertical
    max_thrust_accel: float  # m/s^2, max thrust / mass (norm of a - g)
    max_down_accel: float  # m/s^2, largest downward acceleration asked for (> 0)
    g: float = 9.81  # m/s^2


def limits_for(profile: LabProfile, mass: float, max_thrust: float, max_tilt_deg: float,
               min_thrust: float = 0.0, g: float = 9.81, max_jerk: float = DEFAULT_MAX_JERK) -> FeasibleLimits:
    """Return the plan's limits: the profile's speed/accel and the vehicle's thrust/tilt, each with margin.

    ``mass`` kg, ``max_thrust``/``min_thrust`` N (all motors), ``max_tilt_deg`` deg.
    """
    lim = profile.limits
    free_fall = max(g - min_thrust / mass, 0.0)
    return FeasibleLimits(
        max_speed=lim.max_speed,  # the profile's own limits, exactly: `hil check` judges against them
        max_accel=lim.max_accel,
        max_jerk=LIMIT_MARGIN * max_jerk,
        max_tilt_deg=LIMIT_MARGIN * max_tilt_deg,
        # a vehicle that cannot hover with margin still gets a plan (hil check warns about its thrust)
        max_thrust_accel=max(LIMIT_MARGIN * max_thrust / mass, HOVER_FLOOR * g),
        max_down_accel=DOWN_MARGIN * free_fall,
        g=g,
    )


@dataclass(frozen=True, eq=False)
class FeasiblePath:
    """The feasible reference on the ankle path's time grid (lab frame, z up); read-only arrays."""

    t: np.ndarray  # (N,) s, as the placed path
    pos: np.ndarray  # (N, 3) m
    vel: np.ndarray  # (N, 3) m/s, central differences of pos
    acc: np.ndarray  # (N, 3) m/s^2, second differences of pos
    deviation: np.ndarray  # (N,) m, |pos - placed ankle path|
    limits: FeasibleLimits

    @property
    def max_deviation_m(self) -> float:
        """Return the largest distance (m) between the reference and the ankle path."""
        return float(self.deviation.max()) if self.deviation.size else 0.0

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (pos, vel, acc) at times ``t`` (s), linearly interpolated, held beyond both ends."""
        t = np.asarray(t, dtype=np.float64)
        out = []
        for arr in (self.pos, self.vel, self.acc):
            out.append(np.stack([np.interp(t, self.t, arr[:, i]) for i in range(3)], axis=1))
        end = t > self.t[-1]
        out[1][end] = 0.0  # the plan is at rest after the last sample
        out[2][end] = 0.0
        return out[0], out[1], out[2]


def feasible_reference(t: np.ndarray, pos: np.ndarray, profile: LabProfile, limits: FeasibleLimits) -> FeasiblePath:
    """Return the feasible reference of the placed path ``pos`` (N, 3) at times ``t`` (N,).

    A path whose y varies (a 3D trajectory) is planned on all three axes (`_solve_3d`).
    Raises SafetyRefusal when the solver fails (it does not on a convex problem with a
    feasible start at rest).
    """
    t = np.asarray(t, dtype=np.float64)
    pos = np.asarray(pos, dtype=np.float64)
    n = t.shape[0]
    if pos.shape != (n, 3) or n < 2:
        raise ValueError(f"feasible_reference: pos must be (N, 3) with N >= 2, got {pos.shape}")
    lo = np.asarray(profile.fence.inner_min)
    hi = np.asarray(profile.fence.inner_max)
    target = np.clip(pos, lo, hi)
    h = float(np.median(np.diff(t)))
    n_pad = max(3, int(math.ceil(PAD_S / h)))
    grid = np.concatenate((t[0] - h * np.arange(3, 0, -1), t, t[-1] + h * np.arange(1, n_pad + 1)))
    v3 = np.zeros((n, 3))
    a3 = np.zeros((n, 3))
    if np.ptp(pos[:, 1]) > 1e-12:  # a 3D trajectory: y is planned too
        xyz = _solve_3d(grid, target, n_pad, lo, hi, limits)
        out = xyz[3:3 + n].copy()
        vel, acc = _derivatives(grid, xyz)
        v3[:], a3[:] = vel[3:3 + n], acc[3:3 + n]
    else:
        xz = _solve(grid, target[:, [0, 2]], n_pad, lo[[0, 2]], hi[[0, 2]], limits)
        out = np.empty((n, 3))
        out[:, 0], out[:, 1], out[:, 2] = xz[3:3 + n, 0], pos[0, 1], xz[3:3 + n, 1]
        vel, acc = _derivatives(grid, xz)
        v3[:, [0, 2]] = vel[3:3 + n]
        a3[:, [0, 2]] = acc[3:3 + n]
    dev = np.linalg.norm(out - pos, axis=1)
    fp = FeasiblePath(t=t.copy(), pos=out, vel=v3, acc=a3, deviation=dev, limits=limits)
    for name in ("t", "pos", "vel", "acc", "deviation"):
        getattr(fp, name).setflags(write=False)
    return fp


# -- the programme ------------------------------------------------------------------------------


def _diff_ops(grid: np.ndarray) -> tuple[Any, Any, Any]:  # scipy.sparse matrices (scipy is untyped)
    """Return sparse (velocity, acceleration, jerk) difference operators on ``grid`` (one axis)."""
    import scipy.sparse as sp  # lazy: scipy (~1.4 s to import), only when this runs

    m = grid.shape[0]
    hs = np.diff(grid)
    d1 = sp.diags([-1.0 / hs, 1.0 / hs], [0, 1], shape=(m - 1, m), format="csr")  # v at midpoints
    hm = 0.5 * (hs[1:] + hs[:-1])
    e = sp.diags([-1.0 / hm, 1.0 / hm], [0, 1], shape=(m - 2, m - 1), format="csr")
    d2 = (e @ d1).tocsr()  # a at interior samples 1..m-2
    hj = hs[1:-1]
    f = sp.diags([-1.0 / hj, 1.0 / hj], [0, 1], shape=(m - 3, m - 2), format="csr")
    d3 = (f @ d2).tocsr()  # jerk between interior samples
    return d1, d2, d3


def _polygon(count: int) -> tuple[np.ndarray, float]:
    """Return the (count, 2) facet normals of an inscribed polygon of a unit disc and its apothem."""
    ang = (np.arange(count) + 0.5) * (2.0 * math.pi / count)
    return np.stack([np.cos(ang), np.sin(ang)], axis=1), math.cos(math.pi / count)


def _norm_rows(op: Any, radius: float, normals: np.ndarray, apothem: float,
               offset: tuple[float, float] = (0.0, 0.0)) -> tuple[Any, np.ndarray]:
    """Return (A, upper) rows saying |op @ (x, z) + offset| <= radius via the polygon facets."""
    import scipy.sparse as sp  # lazy: scipy (~1.4 s to import), only when this runs

    blocks, upper = [], []
    rows = op.shape[0]
    for nx, nz in normals:
        blocks.append(sp.hstack([nx * op, nz * op]))
        upper.append(np.full(rows, radius * apothem - (nx * offset[0] + nz * offset[1])))
    return sp.vstack(blocks), np.concatenate(upper)


def _constraints(grid: np.ndarray, n_pad: int, lo: np.ndarray, hi: np.ndarray, lim: FeasibleLimits,
                 start: np.ndarray) -> tuple[Any, np.ndarray, np.ndarray]:
    """Return (A, l, u) of the whole programme on ``grid`` (two stacked axes: x then z)."""
    import scipy.sparse as sp  # lazy: scipy (~1.4 s to import), only when this runs

    m = grid.shape[0]
    d1, d2, d3 = _diff_ops(grid)
    zero2 = sp.csr_matrix(d2.shape)
    normals, apothem = _polygon(FACETS)
    a_rows, lows, ups = [], [], []

    def add(a: Any, low: float | np.ndarray, up: float | np.ndarray) -> None:
        a_rows.append(sp.csr_matrix(a))
        lows.append(np.broadcast_to(low, (a.shape[0],)).astype(float))
        ups.append(np.broadcast_to(up, (a.shape[0],)).astype(float))

    a, u = _norm_rows(d1, lim.max_speed, normals, apothem)
    add(a, -np.inf, u)
    a, u = _norm_rows(d2, lim.max_accel, normals, apothem)
    add(a, -np.inf, u)
    # the motors' cap: |(a_x, a_z + g)| <= T/m, on the upper half of the polygon only (a_z + g > 0 anyway)
    up = normals[normals[:, 1] > 0.0]
    a, u = _norm_rows(d2, lim.max_thrust_accel, up, apothem, offset=(0.0, lim.g))
    add(a, -np.inf, u)
    tan = math.tan(math.radians(lim.max_tilt_deg))
    add(sp.hstack([d2, -tan * d2]), -np.inf, tan * lim.g)  # a_x - tan a_z <= tan g
    add(sp.hstack([-d2, -tan * d2]), -np.inf, tan * lim.g)
    add(sp.hstack([zero2, d2]), -lim.max_down_accel, np.inf)
    add(sp.block_diag([d3, d3]), -lim.max_jerk, lim.max_jerk)
    eye = sp.identity(2 * m, format="csr")
    low = np.concatenate([np.full(m, lo[0]), np.full(m, lo[1])])
    high = np.concatenate([np.full(m, hi[0]), np.full(m, hi[1])])
    for axis in range(2):  # rest before the first sample: p_-3 .. p_0 = r_0
        for k in range(4):
            low[axis * m + k] = high[axis * m + k] = start[axis]
    add(eye, low, high)
    # rest after the last sample: the last three padded positions are equal
    tail = sp.lil_matrix((4, 2 * m))
    for axis in range(2):
        for j, k in enumerate((m - 3, m - 2)):
            tail[2 * axis + j, axis * m + k] = 1.0
            tail[2 * axis + j, axis * m + k + 1] = -1.0
    add(tail.tocsr(), 0.0, 0.0)
    return sp.vstack(a_rows, format="csc"), np.concatenate(lows), np.concatenate(ups)


def _solve(grid: np.ndarray, target: np.ndarray, n_pad: int, lo: np.ndarray, hi: np.ndarray,
           lim: FeasibleLimits) -> np.ndarray:
    """Return the (m, 2) positions (x, z) of the programme on ``grid`` (padded) tracking ``target`` (N, 2)."""
    import scipy.sparse as sp  # lazy: scipy (~1.4 s to import), only when this runs

    m = grid.shape[0]
    n = target.shape[0]
    ref = np.concatenate([np.repeat(target[:1], 3, axis=0), target, np.repeat(target[-1:], n_pad, axis=0)])
    w = np.ones(m)
    w[3 + n:] = 0.0  # the padding only has to come to rest, not stay on the last point
    _, _, d3 = _diff_ops(grid)
    h = float(np.median(np.diff(grid)))
    jw = JERK_WEIGHT * h * h / (JERK_SCALE * JERK_SCALE)
    p_axis = sp.diags(w) + jw * (d3.T @ d3)
    p = sp.block_diag([p_axis, p_axis], format="csc")
    q = -np.concatenate([w * ref[:, 0], w * ref[:, 1]])
    a, low, up = _constraints(grid, n_pad, lo, hi, lim, target[0])
    x = _interior_point(p, q, a, low, up)
    return np.stack([x[:m], x[m:]], axis=1)


def _soc_rows(parts: list[Any], head: Any, b_head: float | np.ndarray,
              b_parts: list[float]) -> tuple[Any, np.ndarray, int]:
    """Return (A, b, dim) of one second-order cone per row k: ``b_head - head_k x >= |b_parts - parts_k x|``.

    ``head`` and each of ``parts`` are (K, 3m) sparse operators; the rows come interleaved cone by cone,
    as Clarabel takes them (``s = b - A x`` in K).
    """
    import scipy.sparse as sp  # lazy: scipy (~1.4 s to import), only when this runs

    rows = head.shape[0]
    dim = 1 + len(parts)
    a = sp.vstack([head] + parts, format="csr")
    b = np.concatenate([np.broadcast_to(b_head, (rows,))] + [np.full(rows, v) for v in b_parts])
    order = (np.arange(dim)[None, :] * rows + np.arange(rows)[:, None]).reshape(-1)  # cone k: rows k, rows+k, ...
    return a[order], b[order], dim


def _solve_3d(grid: np.ndarray, target: np.ndarray, n_pad: int, lo: np.ndarray, hi: np.ndarray,
              lim: FeasibleLimits) -> np.ndarray:
    """Return the (m, 3) positions (x, y, z) of the 3D programme on ``grid`` (padded) tracking ``target`` (N, 3).

    The planar programme's objective, rests and per-axis bounds, with the speed, acceleration,
    thrust and tilt norms as second-order cones.
    """
    import scipy.sparse as sp  # lazy: scipy (~1.4 s to import), only when this runs

    m = grid.shape[0]
    n = target.shape[0]
    ref = np.concatenate([np.repeat(target[:1], 3, axis=0), target, np.repeat(target[-1:], n_pad, axis=0)])
    w = np.ones(m)
    w[3 + n:] = 0.0
    d1, d2, d3 = _diff_ops(grid)
    h = float(np.median(np.diff(grid)))
    jw = JERK_WEIGHT * h * h / (JERK_SCALE * JERK_SCALE)
    p_axis = sp.diags(w) + jw * (d3.T @ d3)
    p = sp.block_diag([p_axis] * 3, format="csc")
    q = -np.concatenate([w * ref[:, i] for i in range(3)])

    def on(op: Any, axis: int) -> Any:  # op acting on one axis of the stacked (x, y, z)
        blocks = [op if i == axis else sp.csr_matrix(op.shape) for i in range(3)]
        return sp.hstack(blocks, format="csr")

    v = [on(d1, i) for i in range(3)]
    a = [on(d2, i) for i in range(3)]
    zero_v, zero_a = sp.csr_matrix(v[0].shape), sp.csr_matrix(a[0].shape)
    tan = math.tan(math.radians(lim.max_tilt_deg))
    cones = [
        _soc_rows(v, zero_v, lim.max_speed, [0.0, 0.0, 0.0]),
        _soc_rows(a, zero_a, lim.max_accel, [0.0, 0.0, 0.0]),
        _soc_rows(a, zero_a, lim.max_thrust_accel, [0.0, 0.0, -lim.g]),  # |(a_x, a_y, a_z + g)| <= T/m
        _soc_rows(a[:2], -tan * a[2], tan * lim.g, [0.0, 0.0]),  # |(a_x, a_y)| <= tan (g + a_z)
    ]
    # linear rows: low <= A x <= up (jerk per axis, falling no faster than allowed, fence, rests)
    eye = sp.identity(3 * m, format="csr")
    low = np.concatenate([np.full(m, lo[i]) for i in range(3)])
    high = np.concatenate([np.full(m, hi[i]) for i in range(3)])
    for axis in range(3):  # rest before the first sample: p_-3 .. p_0 = r_0
        low[axis * m:axis * m + 4] = high[axis * m:axis * m + 4] = target[0, axis]
    tail = sp.lil_matrix((6, 3 * m))
    for axis in range(3):  # rest after the last sample: the last three padded positions are equal
        for j, k in enumerate((m - 3, m - 2)):
            tail[2 * axis + j, axis * m + k] = 1.0
            tail[2 * axis + j, axis * m + k + 1] = -1.0
    jerk = sp.block_diag([d3] * 3, format="csr")
    lin = sp.vstack([jerk, a[2], eye, tail.tocsr()], format="csr")
    lin_low = np.concatenate([np.full(jerk.shape[0], -lim.max_jerk), np.full(m - 2, -lim.max_down_accel), low,
                              np.zeros(6)])
    lin_up = np.concatenate([np.full(jerk.shape[0], lim.max_jerk), np.full(m - 2, np.inf), high, np.zeros(6)])
    x = _interior_point(p, q, lin, lin_low, lin_up, cones)
    return np.stack([x[:m], x[m:2 * m], x[2 * m:]], axis=1)


def _derivatives(grid: np.ndarray, xz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (velocity, acceleration) (m, 2) of ``xz`` on ``grid``: central differences, 0 at the ends."""
    vel = np.zeros_like(xz)
    acc = np.zeros_like(xz)
    hs = np.diff(grid)[:, None]
    v_mid = np.diff(xz, axis=0) / hs
    vel[1:-1] = 0.5 * (v_mid[1:] + v_mid[:-1])
    acc[1:-1] = np.diff(v_mid, axis=0) / (0.5 * (hs[1:] + hs[:-1]))
    return vel, acc


def _interior_point(p: Any, q: np.ndarray, a: Any, low: np.ndarray, up: np.ndarray,
                    socs: list[tuple[Any, np.ndarray, int]] | None = None) -> np.ndarray:
    """Return the minimiser of 1/2 x'Px + q'x subject to low <= Ax <= up (Clarabel, interior point).

    ``socs``: (A, b, dim) blocks of second-order cones ``b - A x`` (see `_soc_rows`), after the linear rows.
    """
    import clarabel  # lazy: clarabel (native solver), only when this runs
    import scipy.sparse as sp  # lazy: scipy (~1.4 s to import), only when this runs

    a = sp.csr_matrix(a)
    eq = np.isfinite(low) & np.isfinite(up) & (low == up)
    has_up = np.isfinite(up) & ~eq
    has_low = np.isfinite(low) & ~eq
    blocks = [a[eq], a[has_up], -a[has_low]]
    b = np.concatenate([up[eq], up[has_up], -low[has_low]])
    cones = [clarabel.ZeroConeT(int(eq.sum())), clarabel.NonnegativeConeT(int(has_up.sum() + has_low.sum()))]
    for a_soc, b_soc, dim in socs or []:
        blocks.append(a_soc)
        b = np.concatenate([b, b_soc])
        cones += [clarabel.SecondOrderConeT(dim)] * (a_soc.shape[0] // dim)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = EPS
    solver = clarabel.DefaultSolver(sp.triu(p, format="csc"), q, sp.vstack(blocks, format="csc"), b, cones, settings)
    sol = solver.solve()
    x = np.asarray(sol.x, dtype=np.float64)
    status = str(sol.status)
    if x.shape != q.shape or not np.all(np.isfinite(x)) or "Solved" not in status:
        # a path the vehicle cannot be shown to fly is refused, never flown unshaped (exit 3)
        raise SafetyRefusal(f"feasible reference: no path within the vehicle's limits could be found for this "
                            f"trajectory (QP solver: {status}); check its time steps and amplitude")
    return x
