"""Motion capture: sources -> zenoh -> Kalman filter -> vehicle (MAVLink) and recorder (zenoh).

Modules: ``pose`` (zenoh payloads), ``track`` (per-body Kalman filter with
gating, coasting, loss), ``vehicle_link`` (ODOMETRY / VISION_POSITION_ESTIMATE
in NED), ``bridge`` (wiring and watchdog), ``sources`` (real systems through
``motioncapture``), ``spawn`` (run ``hil bridge`` as a child). The zenoh
session itself comes from ``firmware_model.wire.zenoh_session``. See README.md here
for the two-machine lab set-up.
"""

from mocap_bridge.spawn import BridgeProcess, bridge_command, spawn_bridge

__all__ = ["BridgeProcess", "bridge_command", "spawn_bridge"]
