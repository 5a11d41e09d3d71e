"""The supervisor and its port 9 (crazyflie-firmware supervisor.c, supervisor_state_machine.c, crtp_supervisor.c).

State machine (the firmware's transition tables, first match wins), evaluated every commander tick:
PreFlChecksNotPassed -> PreFlChecksPassed (not tumbled) -> Arming (arm request) -> ReadyToFly (the
RPM check passes at once: no bidirectional DSHOT) -> Flying (a motor above idle in the last 2 s) ->
Landed (motors idle 2 s) -> Reset (landed 3 s, or disarmed) -> PreFlChecksNotPassed. Flying ->
WarningLevelOut (setpoint older than 500 ms; back when fresh); Flying/WarningLevelOut ->
ExceptFreeFall (setpoint older than 2 s, or an emergency stop) -> Locked, for good (the firmware
needs a reboot; so does the emulator: restart it). ReadyToFly -> PreFlChecksNotPassed after the
30 s preflight timeout. Flying -> Crashed when tumbled (tilt beyond 60 deg for 1 s, or upside down
0.1 s; the model's attitude stands in for the accelerometer); crash recovery clears it once level.
Auto-arming is the CF2 default (CONFIG_MOTORS_REQUIRE_ARMING=n): PreFlChecksPassed arms itself.
Port 9: channel 0 info (GET_STATE_BITFIELD 0x0C -> 0x8C + u16), channel 1 commands (arm 1,
recover 2, emergency stop 3, emergency-stop watchdog 4); replies carry cmd | 0x80.
"""

from __future__ import annotations

import struct

from firmware_model.crtp.packet import PORT_SUPERVISOR, Packet

INFO_CH, COMMAND_CH = 0, 1
CMD_ARM, CMD_RECOVER, CMD_ESTOP, CMD_ESTOP_WATCHDOG, CMD_GET_STATE_BITFIELD = 0x01, 0x02, 0x03, 0x04, 0x0C
RESPONSE = 0x80

NOT_PASSED, PASSED, ARMING, READY, FLYING, LANDED, RESET, LEVEL_OUT, FREE_FALL, LOCKED, CRASHED = (
    "PreFlChecksNotPassed", "PreFlChecksPassed", "Arming", "ReadyToFly", "Flying", "Landed", "Reset",
    "WarningLevelOut", "ExceptFreeFall", "Locked", "Crashed")
CAN_FLY = (READY, FLYING, LEVEL_OUT, LANDED)
MOTORS_ALLOWED = (ARMING, READY, FLYING, LEVEL_OUT, LANDED)

IS_FLYING_HYSTERESIS_S = 2.0
WDT_WARNING_S, WDT_TIMEOUT_S = 0.5, 2.0  # COMMANDER_WDT_TIMEOUT_STABILIZE / _SHUTDOWN
ESTOP_WATCHDOG_S = 1.0  # DEFAULT_EMERGENCY_STOP_WATCHDOG_TIMEOUT
TILT_COS, TILT_S, UPSIDE_DOWN_COS, UPSIDE_DOWN_S = 0.5, 1.0, -0.2, 0.1  # platform_defaults.h tumble check


class Supervisor:
    """The supervisor's state, conditions and port-9 handler."""

    def __init__(self, auto_arming: bool = True) -> None:
        self.auto_arming = auto_arming
        self.state = NOT_PASSED
        self.armed = False
        self.crashed = False
        self.estop_requested = False
        self.param_stop = 0  # stabilizer.stop
        self.preflight_timeout_s = 30.0  # supervisor.prefltTimeout (PREFLIGHT_TIMEOUT_MS)
        self.landed_timeout_s = 3.0  # supervisor.landedTimeout (LANDING_TIMEOUT_MS)
        self._estop_wdt_t: float | None = None
        self._thrust_t: float | None = None
        self._armed_t = 0.0
        self._landed_t: float | None = None
        self._tilt_t: float | None = None
        self.tumbled = False
        self.transitions: list[tuple[float, str, str]] = []  # (t, from, to)

    # --- requests ----------------------------------------------------------------------------
    def request_arming(self, do_arm: bool) -> bool:
        """supervisorRequestArming: True if now in the asked state."""
        if do_arm == self.armed:
            return True
        if do_arm and self.state != PASSED:
            return False
        self.armed = do_arm
        return True

    def request_recovery(self) -> bool:
        if self.crashed and not self.tumbled:
            self.crashed = False
        return not self.crashed

    @property
    def motors_allowed(self) -> bool:
        return self.state in MOTORS_ALLOWED

    @property
    def locked(self) -> bool:
        return self.state == LOCKED

    # --- the state machine -------------------------------------------------------------------
    def _tumble(self, t: float, up_z: float) -> bool:
        if up_z >= TILT_COS:
            self._tilt_t = None
            return False
        if self._tilt_t is None:
            self._tilt_t = t
        held = t - self._tilt_t
        return held > TILT_S or (up_z < UPSIDE_DOWN_COS and held > UPSIDE_DOWN_S)

    def _next(self, s: str, c: dict[str, bool]) -> str:
        estop = c["estop"]
        if s == NOT_PASSED:
            return FREE_FALL if estop else (PASSED if not c["tumbled"] else s)
        if s == PASSED:
            return FREE_FALL if estop else NOT_PASSED if c["tumbled"] else ARMING if c["armed"] else s
        if s == ARMING:
            return FREE_FALL if estop else NOT_PASSED if (c["tumbled"] or not c["armed"]) else READY
        if s == READY:
            if estop:
                return FREE_FALL
            if c["tumbled"] or c["preflight_timeout"] or not c["armed"]:
                return NOT_PASSED
            return FLYING if c["flying"] else s
        if s == FLYING:
            if c["wdt_timeout"] or estop:
                return FREE_FALL
            if c["tumbled"]:
                return CRASHED
            if not c["armed"]:
                return RESET
            return LEVEL_OUT if c["wdt_warning"] else LANDED if not c["flying"] else s
        if s == LANDED:
            return RESET if (c["landing_timeout"] or not c["armed"]) else FLYING if c["flying"] else s
        if s == LEVEL_OUT:
            if c["wdt_timeout"] or c["tumbled"] or estop:
                return FREE_FALL
            return FLYING if not c["wdt_warning"] else s
        if s == RESET:
            return NOT_PASSED
        if s == FREE_FALL:
            return LOCKED
        if s == CRASHED:
            return LOCKED if estop else NOT_PASSED if not (self.crashed or c["tumbled"]) else s
        return s  # LOCKED

    def update(self, t: float, setpoint_age: float, motors_running: bool, up_z: float) -> None:
        """One supervisor step at ``t`` (s): setpoint age (s), any motor above idle, body z-axis lab z component."""
        if motors_running:
            self._thrust_t = t
        self.tumbled = self._tumble(t, up_z)
        c = {
            "armed": self.armed,
            "flying": self._thrust_t is not None and t - self._thrust_t < IS_FLYING_HYSTERESIS_S,
            "tumbled": self.tumbled,
            "wdt_warning": setpoint_age > WDT_WARNING_S,
            "wdt_timeout": setpoint_age > WDT_TIMEOUT_S,
            "estop": (self.estop_requested or bool(self.param_stop)
                      or (self._estop_wdt_t is not None and t >= self._estop_wdt_t + ESTOP_WATCHDOG_S)),
            "preflight_timeout": self.state == READY and t - self._armed_t > self.preflight_timeout_s,
            "landing_timeout": self._landed_t is not None and t - self._landed_t > self.landed_timeout_s,
        }
        new = self._next(self.state, c)
        if new != self.state:
            self._enter(t, new)

    def _enter(self, t: float, new: str) -> None:
        self.transitions.append((t, self.state, new))
        self.state = new
        if new == READY:
            self._armed_t = t
        if new == LANDED:
            self._landed_t = t
        if new == CRASHED:
            self.crashed = True
        if new not in (ARMING, READY, FLYING, LEVEL_OUT, LANDED):
            self.armed = False
        if self.auto_arming and new == PASSED:
            self.armed = True

    def bitfield(self, hl_active: bool, hl_finished: bool, hl_disabled: bool) -> int:
        """Return supervisor.info (updateLogData's bit layout)."""
        bits = [self.state == PASSED, self.armed, self.auto_arming, self.state in CAN_FLY,
                self.state in (FLYING, LEVEL_OUT), self.tumbled, self.state == LOCKED, self.crashed,
                hl_active, hl_finished, hl_disabled]
        return sum(1 << i for i, b in enumerate(bits) if b)

    # --- port 9 ------------------------------------------------------------------------------
    def handle(self, pk: Packet, t: float, bitfield: int) -> list[Packet]:
        """Return the replies to one port-9 packet."""
        if not pk.data:
            return []
        cmd = pk.data[0]
        if pk.channel == INFO_CH:
            if cmd == CMD_GET_STATE_BITFIELD:
                return [Packet(PORT_SUPERVISOR, INFO_CH, bytes((RESPONSE | cmd,)) + struct.pack("<H", bitfield))]
            if 0 <= cmd - 1 < 11:  # CMD_CAN_BE_ARMED 1 ... CMD_HL_CONTROL_DISABLED 11: one bit each
                return [Packet(PORT_SUPERVISOR, INFO_CH, bytes((RESPONSE | cmd, (bitfield >> (cmd - 1)) & 1)))]
            return []
        if pk.channel != COMMAND_CH:
            return []
        if cmd == CMD_ESTOP:
            self.estop_requested = True
        elif cmd == CMD_ESTOP_WATCHDOG:
            self._estop_wdt_t = t
        elif cmd == CMD_ARM and len(pk.data) >= 2:
            ok = self.request_arming(bool(pk.data[1]))
            return [Packet(PORT_SUPERVISOR, COMMAND_CH, bytes((RESPONSE | cmd, int(ok), int(self.armed))))]
        elif cmd == CMD_RECOVER:
            ok = self.request_recovery()
            return [Packet(PORT_SUPERVISOR, COMMAND_CH, bytes((RESPONSE | cmd, int(ok), int(not self.crashed))))]
        return []
