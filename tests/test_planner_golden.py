"""The emulated high-level commander (firmware_model/crtp/high_level.py) against the real firmware's planner.

tests/data/planner_golden_<tag>.npz (tools/planner_golden.py: planner.c and pptraj.c of each supported
release compiled and driven through ctypes) holds the commands of a flight (takeoff with a yaw turn,
go_to absolute, over a go_to still flying, relative, linear, two trajectories started relative with
timescales, one reversed, a one-frame goTo, land, a go_to from the idle planner, stop) and the setpoint
the firmware's planner gave at 1 kHz. The model gets the same commands as CRTP packets at the same
instants and must give the same setpoint to float32 rounding.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from firmware_model.crazyflie.release import RELEASES
from firmware_model.crtp.high_level import (
    DEFINE_TRAJECTORY,
    GO_TO_2,
    LAND_2,
    LOCATION_MEM,
    POLY4D,
    START_TRAJECTORY_2,
    STOP,
    TAKEOFF_2,
    TYPE_POLY4D,
    Goal,
    HighLevelCommander,
)
from firmware_model.crtp.packet import PORT_SETPOINT_HL, Packet

pytestmark = pytest.mark.sim

DATA = Path(__file__).parent / "data"
TAKEOFF, LAND, GO_TO, START, HALT = 1, 2, 3, 4, 5  # tools/planner_golden.py CODES
# float32 rounding. The firmware computes each piece's coefficients and evaluates them in float32 at float32
# times (ulp 1e-6 s at 10-28 s): positions land within a few um of float64's, and a short piece's derivatives
# within a few 1e-5 of their peak (a 50 ms goTo peaks at 80 m/s and 5,400 m/s^2 here). Per command segment:
# |model - firmware| <= ABS + REL * (the segment's peak |firmware value|).
ABS = {"pos": 1e-5, "vel": 1e-4, "acc": 1e-3, "yaw": 2e-5}  # m, m/s, m/s^2, rad
REL = 5e-5


def _packet(e: np.ndarray) -> bytes:
    code, a = int(e[1]), e[2:]
    if code in (TAKEOFF, LAND):
        return struct.pack("<BBff?f", TAKEOFF_2 if code == TAKEOFF else LAND_2, 0, a[0], a[1], bool(a[2]), a[3])
    if code == GO_TO:
        return struct.pack("<BBBBfffff", GO_TO_2, 0, int(a[0]), int(a[1]), *a[2:7])
    if code == START:
        return struct.pack("<BBBBBBf", START_TRAJECTORY_2, 0, int(a[0]), int(a[1]), int(a[2]), int(a[4]), a[3])
    return bytes((STOP, 0))


def _model_flight(gold) -> tuple[np.ndarray, np.ndarray]:
    """Return (valid, pos vel acc yaw rows) of the model flying the golden file's commands at its instants."""
    hl = HighLevelCommander()
    st = gold["state"]
    here = Goal((st[0], st[1], st[2]), (st[3], st[4], st[5]), (0.0, 0.0, 0.0), float(st[6]))
    offset = 0
    for ident, pieces in enumerate(gold["pieces"]):  # the trajectory memory and its definitions, as cflib uploads
        for k, piece in enumerate(pieces):
            POLY4D.pack_into(hl.memory, offset + k * POLY4D.size, *piece.tolist())
        d = struct.pack("<BBBBIB", DEFINE_TRAJECTORY, ident, LOCATION_MEM, TYPE_POLY4D, offset, len(pieces))
        assert hl.handle(Packet(PORT_SETPOINT_HL, 0, d), 0.0, here)[0].data[3] == 0
        offset += len(pieces) * POLY4D.size
    events, ts = gold["events"], gold["t"].astype(np.float64)
    valid, rows, k = np.zeros(len(ts), bool), np.zeros((len(ts), 10)), 0
    for i, t in enumerate(ts):
        while k < len(events) and events[k, 0] <= t + 1e-7:
            reply = hl.handle(Packet(PORT_SETPOINT_HL, 0, _packet(events[k])), t, here)
            assert reply[0].data[3] == 0, f"command {k} refused: errno {reply[0].data[3]}"
            k += 1
        g = hl.goal(t)
        if g is not None:
            valid[i] = True
            rows[i] = (*g.pos, *g.vel, *g.acc, g.yaw)
    return valid, rows


@pytest.mark.parametrize("tag", RELEASES)
def test_planner_setpoints_match_the_firmware_planner(tag):
    gold = np.load(DATA / f"planner_golden_{tag}.npz")
    out = gold["out"].astype(np.float64)
    valid, rows = _model_flight(gold)
    fw_valid = out[:, 0] == 1.0
    differ = np.flatnonzero(valid != fw_valid)  # flying vs idle (the null setpoint: motors off)
    assert not len(differ), f"{tag}: the planner is active at other instants: {gold['t'][differ[:5]]}"
    both = valid & fw_valid
    assert both.sum() > 10_000
    segment = np.searchsorted(gold["events"][:, 0], gold["t"], side="right")  # the command flown at each sample
    for name, cols, fw_cols in (("pos", slice(0, 3), slice(1, 4)), ("vel", slice(3, 6), slice(4, 7)),
                                ("acc", slice(6, 9), slice(7, 10)), ("yaw", slice(9, 10), slice(10, 11))):
        for seg in np.unique(segment[both]):
            m = both & (segment == seg)
            fw = out[m, fw_cols]
            err = np.abs(rows[m, cols] - fw).max()
            bound = ABS[name] + REL * np.abs(fw).max()
            t0 = gold["events"][seg - 1, 0]
            assert err <= bound, f"{tag}: {name} off by {err:.3g} (bound {bound:.3g}) after the command at {t0} s"
