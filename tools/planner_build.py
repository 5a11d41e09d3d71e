"""Compile the real crazyflie-firmware high-level planner into a shared library (development tool).

As tools/firmware_build.py does for the controllers: nothing of the firmware is stored here. From a
checkout, planner.c, pptraj.c and pptraj_compressed.c (planner.c links its compressed evaluation) are
compiled with a generated harness (``HARNESS_C``) that does what crtp_commander_high_level.c does
around them, without FreeRTOS: the "last known setpoint" (``pos``, ``vel``, ``yaw``) taken from the
state while the planner is stopped and from the plan while it flies (crtpCommanderHighLevelGetSetpoint),
takeoff_2 / land_2 from it, go_to_2 from the state when stopped (acceleration and yaw rate zero) and
from the current goal otherwise, start_trajectory_2 with ``pos`` and ``yaw`` as the start. Times are
float32 seconds, as the firmware's ``usecTimestamp() / 1e6``.

planner.c includes arm_math.h (CMSIS-DSP, a submodule not in a tag's archive) for PI only, and debug.h
for DEBUG_PRINT: both are generated stubs. 2023.02's planner has no linear goTo and no relative yaw:
``-DLAYOUT_2023`` calls its signatures (a linear goTo is refused there, the caller's job).
"""

from __future__ import annotations

import ctypes
import subprocess
import tempfile
from pathlib import Path

SOURCES = ("src/modules/src/planner.c", "src/modules/src/pptraj.c", "src/modules/src/pptraj_compressed.c")
INCLUDES = ("src/modules/interface", "src/utils/interface", "src/config")

HARNESS_C = r"""
#include <math.h>
#include <string.h>
#include "planner.h"

static struct planner planner;
static struct piecewise_traj trajectory;
static struct poly4d pieces[32];
static struct vec pos, vel;
static float yaw;

void h_init(void) { plan_init(&planner); pos = vzero(); vel = vzero(); yaw = 0; }

/* crtpCommanderHighLevelGetSetpoint at t with the state st (x y z vx vy vz yaw_rad);
   out: valid pos[3] vel[3] acc[3] yaw omega_z state (0 idle 1 flying 2 landing 3 disabled) */
void h_setpoint(float t, const float* st, float* out) {
  struct traj_eval ev = plan_current_goal(&planner, t);
  memset(out, 0, 13 * sizeof(float));
  if (plan_is_disabled(&planner) || plan_is_stopped(&planner)) {
    pos = mkvec(st[0], st[1], st[2]); vel = mkvec(st[3], st[4], st[5]); yaw = st[6];
  } else if (is_traj_eval_valid(&ev)) {
    out[0] = 1;
    out[1] = ev.pos.x; out[2] = ev.pos.y; out[3] = ev.pos.z;
    out[4] = ev.vel.x; out[5] = ev.vel.y; out[6] = ev.vel.z;
    out[7] = ev.acc.x; out[8] = ev.acc.y; out[9] = ev.acc.z;
    out[10] = ev.yaw; out[11] = ev.omega.z;
    pos = ev.pos; vel = ev.vel; yaw = ev.yaw;
  } else {
    plan_disable(&planner);
  }
  out[12] = planner.state;
}

int h_takeoff(float height, float hover_yaw, int use_current, float duration, float t) {
  return plan_takeoff(&planner, pos, yaw, height, use_current ? yaw : hover_yaw, duration, t);
}

int h_land(float height, float hover_yaw, int use_current, float duration, float t) {
  return plan_land(&planner, pos, yaw, height, use_current ? yaw : hover_yaw, duration, t);
}

void h_stop(void) { plan_stop(&planner); }

int h_go_to(int relative, int linear, float x, float y, float z, float gyaw, float duration, float t) {
  struct vec hover = mkvec(x, y, z);
  static struct traj_eval ev;
  if (plan_is_disabled(&planner) || plan_is_stopped(&planner)) {
    memset(&ev, 0, sizeof(ev));
    ev.pos = pos; ev.vel = vel; ev.yaw = yaw;
#ifdef LAYOUT_2023
    return plan_go_to_from(&planner, &ev, relative, hover, gyaw, duration, t);
#else
    return plan_go_to_from(&planner, &ev, relative, linear, hover, gyaw, duration, t);
#endif
  }
#ifdef LAYOUT_2023
  return plan_go_to(&planner, relative, hover, gyaw, duration, t);
#else
  return plan_go_to(&planner, relative, linear, hover, gyaw, duration, t);
#endif
}

/* coef: n pieces of 33 floats (struct poly4d: p[4][8], duration) */
int h_start_trajectory(const float* coef, int n, float timescale, int relative, int relative_yaw, int reversed,
                       float t) {
  memcpy(pieces, coef, n * sizeof(struct poly4d));
  trajectory.t_begin = t;
  trajectory.timescale = timescale;
  trajectory.n_pieces = n;
  trajectory.pieces = pieces;
#ifdef LAYOUT_2023
  return plan_start_trajectory(&planner, &trajectory, reversed, relative, pos);
#else
  return plan_start_trajectory(&planner, &trajectory, reversed, relative, relative_yaw, pos, yaw);
#endif
}
"""


def is_2023(fw: Path) -> bool:
    """Return True if checkout ``fw``'s planner is 2023.02's (no linear goTo)."""
    return "bool linear" not in (fw / "src/modules/interface/planner.h").read_text()


def build(fw: Path, workdir: Path) -> Path:
    """Compile the planner of checkout ``fw`` in ``workdir``; return the library's path."""
    gen = workdir / "generated"
    gen.mkdir(parents=True, exist_ok=True)
    (gen / "arm_math.h").write_text("#define PI 3.14159265358979f\n")  # CMSIS-DSP's, the one name planner.c uses
    (gen / "debug.h").write_text("#define DEBUG_PRINT(...)\n")
    (workdir / "planner_harness.c").write_text(HARNESS_C)
    lib = workdir / "libcf_planner.so"
    incs = [f"-I{gen}"] + [f"-I{fw / d}" for d in INCLUDES]
    srcs = [str(fw / s) for s in SOURCES] + [str(workdir / "planner_harness.c")]
    defs = ["-DLAYOUT_2023"] if is_2023(fw) else []
    cmd = ["gcc", "-shared", "-fPIC", "-O2", "-ffp-contract=off", "-fno-strict-aliasing", "-DUNIT_TEST_MODE",
           "-w", *defs, *incs, *srcs, "-lm", "-o", str(lib)]
    subprocess.run(cmd, check=True)
    return lib


class Planner:
    """The compiled planner (and the high-level commander's handling around it), driven through ctypes."""

    def __init__(self, fw: Path, workdir: Path | None = None) -> None:
        self._tmp = None if workdir is not None else tempfile.TemporaryDirectory(prefix="cf_planner_")
        wd = workdir if workdir is not None else Path(self._tmp.name)
        self.linear = not is_2023(fw)
        self.lib = ctypes.CDLL(str(build(fw, wd)))
        f, i, fp = ctypes.c_float, ctypes.c_int, ctypes.POINTER(ctypes.c_float)
        self.lib.h_setpoint.argtypes = (f, fp, fp)
        self.lib.h_takeoff.argtypes = (f, f, i, f, f)
        self.lib.h_land.argtypes = (f, f, i, f, f)
        self.lib.h_go_to.argtypes = (i, i, f, f, f, f, f, f)
        self.lib.h_start_trajectory.argtypes = (fp, i, f, i, i, i, f)
        self._st = (ctypes.c_float * 7)()
        self._out = (ctypes.c_float * 13)()

    def init(self) -> None:
        """plan_init, and the last known setpoint at the origin."""
        self.lib.h_init()

    def setpoint(self, t: float, state) -> list[float]:
        """Return the high-level setpoint at ``t`` (13 numbers, see HARNESS_C h_setpoint) for ``state`` (7)."""
        for k in range(7):
            self._st[k] = state[k]
        self.lib.h_setpoint(t, self._st, self._out)
        return list(self._out)

    def takeoff(self, height: float, yaw: float, use_current: bool, duration: float, t: float) -> int:
        return int(self.lib.h_takeoff(height, yaw, int(use_current), duration, t))

    def land(self, height: float, yaw: float, use_current: bool, duration: float, t: float) -> int:
        return int(self.lib.h_land(height, yaw, int(use_current), duration, t))

    def stop(self) -> None:
        self.lib.h_stop()

    def go_to(self, relative: bool, linear: bool, x: float, y: float, z: float, yaw: float, duration: float,
              t: float) -> int:
        return int(self.lib.h_go_to(int(relative), int(linear), x, y, z, yaw, duration, t))

    def start_trajectory(self, coef, timescale: float, relative: bool, relative_yaw: bool, reversed_: bool,
                         t: float) -> int:
        """Fly ``coef`` (n x 33 floats: struct poly4d) from ``t``."""
        flat = [float(c) for row in coef for c in row]
        buf = (ctypes.c_float * len(flat))(*flat)
        return int(self.lib.h_start_trajectory(buf, len(coef), timescale, int(relative), int(relative_yaw),
                                               int(reversed_), t))
