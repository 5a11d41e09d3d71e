"""The firmware's own parameter names (crazyflie-firmware's param groups) for the emulated controllers' gains.

A real Crazyflie exposes its controller gains as ``group.name`` parameters
(PARAM_GROUP_START / PARAM_ADD in the controller sources). This table maps each
of them to the ``Gain`` of the emulated controller that plays its role, so a
GAINS.toml written by `hil tune` in the firmware's names applies unchanged to
the emulator and to a real vehicle. Names checked against crazyflie-firmware
at commit 2a18fc299d7b (2026-08-21):

- pid: src/modules/src/controller/position_controller_pid.c (groups posCtlPid,
  velCtlPid) and attitude_pid_controller.c (pid_attitude, pid_rate);
- mellinger: controller_mellinger.c (ctrlMel);
- lee: controller_lee.c (ctrlLee).

The emulated controllers use one gain for x and y (and for roll and pitch)
where the firmware has one parameter per axis, as the firmware's defaults are
equal: both firmware names map to that gain, and a file giving them different
values is refused. Firmware parameters with no emulated counterpart (the
``*Kff`` feed-forward gains, filter switches, ``yawMaxDelta``) are not listed,
and the emulated gains the firmware fixes at compile time (the 20 Hz filter
cutoffs, the integration limits of pid.h) have no firmware name.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Mapping


def _pid() -> tuple[tuple[str, str], ...]:
    rows: list[tuple[str, str]] = []
    for k in ("Kp", "Ki", "Kd"):
        rows += [(f"posCtlPid.x{k}", f"CF_PID_XY_{k.upper()}"), (f"posCtlPid.y{k}", f"CF_PID_XY_{k.upper()}"),
                 (f"posCtlPid.z{k}", f"CF_PID_Z_{k.upper()}"),
                 (f"velCtlPid.vx{k}", f"CF_PID_VXY_{k.upper()}"), (f"velCtlPid.vy{k}", f"CF_PID_VXY_{k.upper()}"),
                 (f"velCtlPid.vz{k}", f"CF_PID_VZ_{k.upper()}")]
    for k in ("kp", "ki", "kd"):
        rows += [(f"pid_attitude.roll_{k}", f"CF_PID_RP_{k.upper()}"),
                 (f"pid_attitude.pitch_{k}", f"CF_PID_RP_{k.upper()}"),
                 (f"pid_attitude.yaw_{k}", f"CF_PID_YAW_{k.upper()}"),
                 (f"pid_rate.roll_{k}", f"CF_PID_RPR_{k.upper()}"), (f"pid_rate.pitch_{k}", f"CF_PID_RPR_{k.upper()}"),
                 (f"pid_rate.yaw_{k}", f"CF_PID_YAWR_{k.upper()}")]
    rows += [("posCtlPid.rLimit", "CF_PID_RP_LIM"), ("posCtlPid.pLimit", "CF_PID_RP_LIM"),
             ("posCtlPid.xVelMax", "CF_PID_VXY_MAX"), ("posCtlPid.yVelMax", "CF_PID_VXY_MAX"),
             ("posCtlPid.zVelMax", "CF_PID_VZ_MAX"),
             ("posCtlPid.thrustBase", "CF_PID_THR_BASE"), ("posCtlPid.thrustMin", "CF_PID_THR_MIN")]
    return tuple(rows)


def _mellinger() -> tuple[tuple[str, str], ...]:
    names = ("mass", "massThrust", "kp_xy", "kd_xy", "ki_xy", "i_range_xy", "kp_z", "kd_z", "ki_z", "i_range_z",
             "kR_xy", "kw_xy", "ki_m_xy", "i_range_m_xy", "kR_z", "kw_z", "ki_m_z", "i_range_m_z", "kd_omega_rp")
    gains = ("MASS", "MTHRUST", "KP_XY", "KD_XY", "KI_XY", "IR_XY", "KP_Z", "KD_Z", "KI_Z", "IR_Z",
             "KR_XY", "KW_XY", "KI_M_XY", "IR_M_XY", "KR_Z", "KW_Z", "KI_M_Z", "IR_M_Z", "KD_OM_RP")
    return tuple((f"ctrlMel.{n}", f"CF_MEL_{g}") for n, g in zip(names, gains, strict=True))


def _lee() -> tuple[tuple[str, str], ...]:
    rows: list[tuple[str, str]] = [("ctrlLee.mass", "CF_LEE_MASS")]
    for fw, gain in (("Kpos_P", "KP"), ("Kpos_D", "KD"), ("Kpos_I", "KI")):
        rows += [(f"ctrlLee.{fw}x", f"CF_LEE_{gain}_XY"), (f"ctrlLee.{fw}y", f"CF_LEE_{gain}_XY"),
                 (f"ctrlLee.{fw}z", f"CF_LEE_{gain}_Z")]
    rows += [("ctrlLee.Kpos_P_limit", "CF_LEE_EP_LIM"), ("ctrlLee.Kpos_D_limit", "CF_LEE_EV_LIM")]
    for fw, gain in (("KR", "KR"), ("Kw", "KW"), ("KI", "KI_R")):
        rows += [(f"ctrlLee.{fw}_x", f"CF_LEE_{gain}_XY"), (f"ctrlLee.{fw}_y", f"CF_LEE_{gain}_XY"),
                 (f"ctrlLee.{fw}_z", f"CF_LEE_{gain}_Z")]
    rows += [("ctrlLee.J_x", "CF_LEE_JXX"), ("ctrlLee.J_y", "CF_LEE_JYY"), ("ctrlLee.J_z", "CF_LEE_JZZ")]
    return tuple(rows)


# controller -> firmware parameter name -> emulated gain name (Gain.name of that controller).
FIRMWARE_PARAMS: Mapping[str, Mapping[str, str]] = MappingProxyType({
    "pid": MappingProxyType(dict(_pid())),
    "mellinger": MappingProxyType(dict(_mellinger())),
    "lee": MappingProxyType(dict(_lee())),
})


def firmware_names(controller: str, gain: str) -> tuple[str, ...]:
    """Return the firmware parameter names that ``gain`` of ``controller`` stands for (empty if none)."""
    return tuple(fw for fw, g in FIRMWARE_PARAMS.get(controller, {}).items() if g == gain)
