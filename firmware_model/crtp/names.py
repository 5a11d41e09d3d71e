"""The firmware's parameter and log names for what the model has, bound to a ``CrtpVehicle``.

Parameter groups and names, types and flags are crazyflie-firmware's (position_controller_pid.c,
attitude_pid_controller.c, controller_mellinger.c, controller_lee.c, stabilizer.c, commander.c,
crtp_commander_high_level.c, supervisor.c, version.vtpl); each maps onto one of the model's gains
(firmware_model.crazyflie.controllers). Where the model has one gain for two firmware axes (x and y
of the pid position loops, roll and pitch of the attitude loops, the Lee xy gains) both names
reach that one gain: writing either sets both. ``stabilizer.controller`` takes the firmware's
ControllerType (controller.h): 0 AutoSelect (the pid, as the firmware's default), 1 PID,
2 Mellinger, 3 INDI, 4 Brescianini, 5 Lee; INDI and Brescianini are not modelled, so a write of
3 or 4 leaves the controller as it was (the reply carries the value in force).
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, Sequence

from firmware_model.crtp import log as L
from firmware_model.crtp import param as P
from firmware_model.crtp.high_level import HighLevelCommander
from firmware_model.crtp.param import ParamSpec
from firmware_model.crtp.supervisor import Supervisor


class CrtpVehicle(Protocol):
    """What the names bind to: the part of ``firmware_model.crtp.vehicle.CrtpVehicle`` a parameter or log reads."""

    supervisor: Supervisor
    high_level: HighLevelCommander
    en_high_level: int
    log_state: Any  # the latest state the log variables read

    def controller_type(self) -> float:
        """Return the firmware's ControllerType in force."""

    def set_controller_type(self, value: float) -> None:
        """Switch the controller as a write of ``stabilizer.controller`` does."""

    def gain(self, controller: str, gain: str) -> float:
        """Return the emulated ``gain`` of ``controller``."""

    def set_gain(self, controller: str, gain: str, value: float) -> None:
        """Set the emulated ``gain`` of ``controller``."""

CONTROLLER_TYPES = {0: "pid", 1: "pid", 2: "mellinger", 5: "lee"}  # ControllerType -> model controller
CONTROLLER_IDS = {"pid": 1, "mellinger": 2, "lee": 5}
FIRMWARE_REVISION0 = 0x2A18FC29  # the crazyflie-firmware commit whose sources the emulator follows

# (group, name, model controller, model gain, type); persistent unless the firmware says otherwise
_PID = [("posCtlPid", f"{a}{k}", f"CF_PID_{m}_{k.upper()}") for a, m in (("x", "XY"), ("y", "XY"), ("z", "Z"))
        for k in ("Kp", "Ki", "Kd")]
_PID += [("posCtlPid", "thrustBase", "CF_PID_THR_BASE"), ("posCtlPid", "thrustMin", "CF_PID_THR_MIN"),
         ("posCtlPid", "rLimit", "CF_PID_RP_LIM"), ("posCtlPid", "pLimit", "CF_PID_RP_LIM"),
         ("posCtlPid", "xVelMax", "CF_PID_VXY_MAX"), ("posCtlPid", "yVelMax", "CF_PID_VXY_MAX"),
         ("posCtlPid", "zVelMax", "CF_PID_VZ_MAX")]
_PID += [("velCtlPid", f"{a}{k}", f"CF_PID_{m}_{k.upper()}") for a, m in (("vx", "VXY"), ("vy", "VXY"), ("vz", "VZ"))
         for k in ("Kp", "Ki", "Kd")]
_PID += [(grp, f"{a}_{k}", f"CF_PID_{m}_{k.upper()}") for grp, axes in
         (("pid_attitude", (("roll", "RP"), ("pitch", "RP"), ("yaw", "YAW"))),
          ("pid_rate", (("roll", "RPR"), ("pitch", "RPR"), ("yaw", "YAWR"))))
         for a, m in axes for k in ("kp", "ki", "kd")]
_MEL_CORE = ("kp_xy", "kd_xy", "ki_xy", "kp_z", "kd_z", "ki_z", "mass", "massThrust", "kR_xy", "kR_z", "kw_xy",
             "kw_z", "ki_m_xy", "ki_m_z", "kd_omega_rp")
_MEL = {"kp_xy": "KP_XY", "kd_xy": "KD_XY", "ki_xy": "KI_XY", "i_range_xy": "IR_XY", "kp_z": "KP_Z", "kd_z": "KD_Z",
        "ki_z": "KI_Z", "i_range_z": "IR_Z", "mass": "MASS", "massThrust": "MTHRUST", "kR_xy": "KR_XY",
        "kR_z": "KR_Z", "kw_xy": "KW_XY", "kw_z": "KW_Z", "ki_m_xy": "KI_M_XY", "ki_m_z": "KI_M_Z",
        "kd_omega_rp": "KD_OM_RP", "i_range_m_xy": "IR_M_XY", "i_range_m_z": "IR_M_Z"}
_LEE = {"KR_x": "KR_XY", "KR_y": "KR_XY", "KR_z": "KR_Z", "KI_x": "KI_R_XY", "KI_y": "KI_R_XY", "KI_z": "KI_R_Z",
        "Kw_x": "KW_XY", "Kw_y": "KW_XY", "Kw_z": "KW_Z", "J_x": "JXX", "J_y": "JYY", "J_z": "JZZ",
        "Kpos_Px": "KP_XY", "Kpos_Py": "KP_XY", "Kpos_Pz": "KP_Z", "Kpos_P_limit": "EP_LIM",
        "Kpos_Dx": "KD_XY", "Kpos_Dy": "KD_XY", "Kpos_Dz": "KD_Z", "Kpos_D_limit": "EV_LIM",
        "Kpos_Ix": "KI_XY", "Kpos_Iy": "KI_XY", "Kpos_Iz": "KI_Z", "mass": "MASS"}


def _gain(v: CrtpVehicle, group: str, name: str, controller: str, gain: str, ctype: int = P.FLOAT,
          core: bool = False, persistent: bool = True) -> ParamSpec:
    return ParamSpec(group, name, ctype, lambda: v.gain(controller, gain),
                     lambda x: v.set_gain(controller, gain, x), core=core, persistent=persistent)


def param_specs(v: CrtpVehicle) -> list[ParamSpec]:
    """Return every parameter of the emulated firmware, in TOC order."""
    specs = [_gain(v, g, n, "pid", m, P.UINT16 if n.startswith("thrust") else P.FLOAT) for g, n, m in _PID]
    specs += [_gain(v, "ctrlMel", n, "mellinger", f"CF_MEL_{m}", core=n in _MEL_CORE) for n, m in _MEL.items()]
    specs += [_gain(v, "ctrlLee", n, "lee", f"CF_LEE_{m}", persistent=False) for n, m in _LEE.items()]
    sup = v.supervisor
    hl = v.high_level
    specs += [
        ParamSpec("stabilizer", "controller", P.UINT8, v.controller_type, v.set_controller_type, core=True),
        ParamSpec("stabilizer", "stop", P.UINT8, lambda: sup.param_stop,
                  lambda x: setattr(sup, "param_stop", int(x)), core=True),
        ParamSpec("commander", "enHighLevel", P.UINT8, lambda: v.en_high_level,
                  lambda x: setattr(v, "en_high_level", int(x)), core=True),
        ParamSpec("hlCommander", "groupmask", P.UINT8, lambda: hl.group_mask,
                  lambda x: setattr(hl, "group_mask", int(x)), core=True),
        ParamSpec("supervisor", "prefltTimeout", P.UINT16, lambda: sup.preflight_timeout_s * 1000.0,
                  lambda x: setattr(sup, "preflight_timeout_s", x / 1000.0), persistent=True),
        ParamSpec("supervisor", "landedTimeout", P.UINT16, lambda: sup.landed_timeout_s * 1000.0,
                  lambda x: setattr(sup, "landed_timeout_s", x / 1000.0), persistent=True),
        # estimator_kalman.c: the estimator clears it once it has reset; the model's estimate has no filter to reset
        ParamSpec("kalman", "resetEstimation", P.UINT8, lambda: 0, lambda x: None, core=True),
        ParamSpec("firmware", "revision0", P.UINT32, lambda: FIRMWARE_REVISION0, None, core=True),
        ParamSpec("firmware", "modified", P.UINT8, lambda: 1, None, core=True),
    ]
    return specs


def _item(values: Callable[[], Sequence[float]], i: int) -> Callable[[], float]:
    """Return a getter of ``values()[i]``, read at every log tick."""
    return lambda: values()[i]


def log_vars(v: CrtpVehicle) -> list[L.LogVar]:
    """Return every log variable of the emulated firmware, in TOC order."""
    e = v.log_state
    out = [L.LogVar("stateEstimate", n, L.FLOAT, _item(lambda: e.est, i), core=True)
           for i, n in enumerate(("x", "y", "z", "vx", "vy", "vz"))]
    out += [L.LogVar("stateEstimate", n, L.FLOAT, _item(lambda: e.att, i), core=True)
            for i, n in enumerate(("roll", "pitch", "yaw"))]
    out += [L.LogVar("stabilizer", n, L.FLOAT, _item(lambda: e.att, i)) for i, n in enumerate(("roll", "pitch", "yaw"))]
    out += [L.LogVar("stabilizer", "thrust", L.FLOAT, lambda: e.thrust)]
    out += [L.LogVar("ctrltarget", n, L.FLOAT, _item(lambda: e.target, i), core=True) for i, n in enumerate("xyz")]
    out += [L.LogVar("pm", "vbat", L.FLOAT, lambda: e.vbat, core=True),
            L.LogVar("pm", "state", L.INT8, lambda: e.pm_state, core=True),
            L.LogVar("supervisor", "info", L.UINT16, lambda: e.info),
            L.LogVar("sys", "canfly", L.UINT8, lambda: (e.info >> 3) & 1, core=True),
            L.LogVar("sys", "isFlying", L.UINT8, lambda: (e.info >> 4) & 1, core=True),
            L.LogVar("sys", "isTumbled", L.UINT8, lambda: (e.info >> 5) & 1, core=True)]
    out += [L.LogVar("locSrv", n, L.FLOAT, _item(lambda: e.loc, i), core=True)
            for i, n in enumerate(("x", "y", "z", "qx", "qy", "qz", "qw"))]
    return out


def firmware_names(controller: str, gain: str) -> list[str]:
    """Return the firmware parameter names (group.name) that hold the model's ``gain`` of ``controller``."""
    if controller == "pid":
        return [f"{g}.{n}" for g, n, m in _PID if m == gain]
    prefix, table, group = {"mellinger": ("CF_MEL_", _MEL, "ctrlMel"), "lee": ("CF_LEE_", _LEE, "ctrlLee")}[controller]
    return [f"{group}.{n}" for n, m in table.items() if prefix + m == gain]
