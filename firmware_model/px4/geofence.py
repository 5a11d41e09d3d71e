"""The vehicle's own geofence: PX4's GF_* parameters plus the lab's box, and what to do on a breach.

The host's guard (`safety.guard`) keeps every setpoint it sends inside the
fence, but a vehicle must not rely on its clients: anything that reaches the
MAVLink port (another script, a ground station, an attacker) could send it
1000 m away. So the PX4-like core checks, as PX4's geofence does:

- every offboard position setpoint before it is used (a setpoint outside is
  refused: the commander keeps the last one it accepted),
- a takeoff's target before the climb (denied when outside: the commander's
  ``fence_breach``), and
- the vehicle's estimated position every commander tick while airborne, the
  takeoff climb included.

The fence is the lab box (``hil emulate``: the profile's ``[fence]``
min/max, the default profile's without ``--profile``; lab frame, z up) and
PX4's cylinder around home:
GF_MAX_HOR_DIST (m, horizontal, 0 = off) and GF_MAX_VER_DIST (m above home,
0 = off). The floor is the box's lower face only for the cylinder's sake:
a vehicle on the floor, and the setpoints a session streams before take-off,
are below a lab fence's minimum height, so z is bounded from above only.

On a breach, GF_ACTION (PX4 values) applies: 0 none (fence off), 1 warning
(STATUSTEXT, the setpoint still refused), 2 Hold mode (PX4's default),
3 Return (no GPS home in a lab: lands, as PX4's RTL falls back to Land),
4 Terminate (not flown here: refused as a value), 5 Land.
The same class serves the emulated vehicle and any vehicle built on
`firmware_model.px4.core.VehicleCore` (the Crazyflie gateway).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from firmware_model.wire.frames import Vec3
from firmware_model.wire.px4 import Px4Mode

GF_NONE, GF_WARN, GF_HOLD, GF_RETURN, GF_LAND = 0, 1, 2, 3, 5
GF_ACTIONS = {GF_NONE: None, GF_WARN: None, GF_HOLD: Px4Mode.HOLD, GF_RETURN: Px4Mode.LAND, GF_LAND: Px4Mode.LAND}
GF_ACTION_DEFAULT = GF_HOLD  # PX4's default GF_ACTION: Hold mode
SEGMENT_STEP_M = 0.02  # m between the points of a mission leg checked against the fence before it is accepted


@dataclass(frozen=True)
class FenceBox:
    """The lab's box (m, lab frame, z up); the vehicle must keep x, y within it and z below ``hi[2]``."""

    lo: Vec3
    hi: Vec3

    def __post_init__(self) -> None:
        if (not all(math.isfinite(v) for v in (*self.lo, *self.hi))
                or not all(a < b for a, b in zip(self.lo, self.hi, strict=True))):
            raise ValueError(f"fence box: need finite lo < hi, got {self.lo} .. {self.hi}")


class VehicleFence:
    """Tells whether a point breaks the fence; ``param`` reads GF_ACTION, GF_MAX_HOR_DIST, GF_MAX_VER_DIST."""

    def __init__(self, box: FenceBox | None, param: Callable[[str], float], home: Vec3) -> None:
        self.box = box
        self._param = param
        self.home = home
        self.zones: tuple[FenceZone, ...] = ()  # the fence a client uploaded (firmware_model.px4.mission)

    @property
    def action(self) -> int:
        """Return GF_ACTION now."""
        return int(self._param("GF_ACTION"))

    @property
    def enabled(self) -> bool:
        """Return False when GF_ACTION is 0 (none): PX4 then ignores every fence."""
        return self.action != GF_NONE

    def breach(self, p: Vec3) -> str | None:
        """Return why position ``p`` (m, lab frame) is outside the fence, or None (also when the fence is off)."""
        if not self.enabled:
            return None
        if not all(math.isfinite(v) for v in p):
            return "position is not finite"
        box = self.box
        if box is not None:
            for i, axis in enumerate("xy"):
                if not box.lo[i] <= p[i] <= box.hi[i]:
                    return f"{axis} = {p[i]:.2f} m outside the lab fence {box.lo[i]:g}..{box.hi[i]:g} m"
            if p[2] > box.hi[2]:
                return f"z = {p[2]:.2f} m above the lab fence's {box.hi[2]:g} m"
        hor = self._param("GF_MAX_HOR_DIST")
        dist = math.hypot(p[0] - self.home[0], p[1] - self.home[1])
        if hor > 0.0 and dist > hor:
            return f"{dist:.2f} m from home, beyond GF_MAX_HOR_DIST {hor:g} m"
        ver = self._param("GF_MAX_VER_DIST")
        if ver > 0.0 and p[2] - self.home[2] > ver:
            return f"{p[2] - self.home[2]:.2f} m above home, beyond GF_MAX_VER_DIST {ver:g} m"
        return self._zone_breach(p[0], p[1])

    def _zone_breach(self, x: float, y: float) -> str | None:
        inclusions = [z for z in self.zones if z.inclusion]
        if inclusions and not any(z.contains(x, y) for z in inclusions):
            return f"({x:.2f}, {y:.2f}) m outside the uploaded inclusion fence"
        for i, zone in enumerate(self.zones):
            if not zone.inclusion and zone.contains(x, y):
                return f"({x:.2f}, {y:.2f}) m inside the uploaded {zone.kind} (zone {i})"
        return None

    def segment_breach(self, a: Vec3, b: Vec3, step_m: float = SEGMENT_STEP_M) -> str | None:
        """Return why some point of the straight leg ``a`` -> ``b`` (m, lab frame) breaks the fence, or None.

        Sampled every ``step_m`` (ends included): the check a mission's legs get before they are flown; in flight
        every commander tick's target is checked again (``breach``).
        """
        n = max(1, int(math.ceil(math.dist(a, b) / step_m)))
        for k in range(n + 1):
            f = k / n
            why = self.breach((a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f, a[2] + (b[2] - a[2]) * f))
            if why is not None:
                return why
        return None

    def widens(self, zone: FenceZone) -> str | None:
        """Return why an uploaded ``zone`` would widen the profile's envelope (the lab box, GF_MAX_HOR_DIST), or None.

        A user's fence may only shrink what the lab allows: every inclusion zone must lie within the box and the
        GF_MAX_HOR_DIST circle; an exclusion zone (or one with no area) only ever removes space.
        """
        if not zone.inclusion or (not zone.vertices and zone.radius <= 0.0):
            return None
        x0, y0, x1, y1 = zone.extent()
        box = self.box
        if box is not None and not (box.lo[0] <= x0 and x1 <= box.hi[0] and box.lo[1] <= y0 and y1 <= box.hi[1]):
            return (f"{zone.kind} spans x {x0:.2f}..{x1:.2f} m, y {y0:.2f}..{y1:.2f} m, beyond the lab fence "
                    f"x {box.lo[0]:g}..{box.hi[0]:g} m, y {box.lo[1]:g}..{box.hi[1]:g} m")
        hor = self._param("GF_MAX_HOR_DIST")
        hx, hy = self.home[0], self.home[1]
        far = (max(math.hypot(vx - hx, vy - hy) for vx, vy in zone.vertices) if zone.vertices
               else math.hypot(zone.center[0] - hx, zone.center[1] - hy) + zone.radius)
        if hor > 0.0 and far > hor:
            return f"{zone.kind} reaches {far:.2f} m from home, beyond GF_MAX_HOR_DIST {hor:g} m"
        return None

    def clamp(self, p: Vec3, margin_m: float = 0.0) -> Vec3:
        """Return ``p`` (m, lab frame) moved the shortest way to ``margin_m`` inside the fence (``p`` if the fence is
        off); the floor is not a bound, as in ``breach``."""
        if not self.enabled:
            return p
        x, y, z = p
        box = self.box
        if box is not None:
            x = min(max(x, box.lo[0] + margin_m), box.hi[0] - margin_m)
            y = min(max(y, box.lo[1] + margin_m), box.hi[1] - margin_m)
            z = min(z, box.hi[2] - margin_m)
        hor = self._param("GF_MAX_HOR_DIST")
        dx, dy = x - self.home[0], y - self.home[1]
        dist = math.hypot(dx, dy)
        if hor > 0.0 and dist > hor - margin_m:
            k = max(0.0, hor - margin_m) / dist
            x, y = self.home[0] + dx * k, self.home[1] + dy * k
        ver = self._param("GF_MAX_VER_DIST")
        if ver > 0.0:
            z = min(z, self.home[2] + ver - margin_m)
        return (x, y, z)

    def response(self) -> Px4Mode | None:
        """Return the mode GF_ACTION switches to on a breach (None: warning only, or none)."""
        return GF_ACTIONS.get(self.action)


@dataclass(frozen=True)
class FenceZone:
    """One zone of a fence a client uploaded (MAVLink mission_type FENCE), in the lab frame (m, x/y only).

    A polygon (``vertices``, at least 3) or a circle (``center``, ``radius``); inclusion or exclusion.
    As PX4's navigator (geofence.cpp): the vehicle must be inside at least one inclusion zone when there is
    one, and outside every exclusion zone; heights are not part of a zone (GF_MAX_VER_DIST and the lab box's
    ceiling bound them).
    """

    inclusion: bool
    vertices: tuple[tuple[float, float], ...] = ()
    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.0  # m; 0 for a polygon

    @property
    def kind(self) -> str:
        """Return a short name for messages: ``inclusion polygon``, ``exclusion circle``, ..."""
        return f"{'inclusion' if self.inclusion else 'exclusion'} {'polygon' if self.vertices else 'circle'}"

    def contains(self, x: float, y: float) -> bool:
        """Return True if lab point (x, y) is inside the zone (ray casting for a polygon)."""
        if not self.vertices:
            return math.hypot(x - self.center[0], y - self.center[1]) < self.radius
        inside = False
        pts = self.vertices
        j = len(pts) - 1
        for i, (xi, yi) in enumerate(pts):
            xj, yj = pts[j]
            if (yi > y) != (yj > y) and x < (xj - xi) * (y - yi) / (yj - yi) + xi:
                inside = not inside
            j = i
        return inside

    def extent(self) -> tuple[float, float, float, float]:
        """Return the zone's bounding box (x_min, y_min, x_max, y_max), m."""
        if not self.vertices:
            cx, cy = self.center
            return cx - self.radius, cy - self.radius, cx + self.radius, cy + self.radius
        xs = [v[0] for v in self.vertices]
        ys = [v[1] for v in self.vertices]
        return min(xs), min(ys), max(xs), max(ys)
