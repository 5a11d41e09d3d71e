"""Motion capture: sources -> zenoh -> Kalman filter -> vehicle (MAVLink) and recorder (zenoh).

Modules: ``track`` (per-body Kalman filter with gating, coasting, loss),
``vehicle_link`` (ODOMETRY / VISION_POSITION_ESTIMATE in NED), ``bridge``
(wiring and watchdog), ``sources`` (real systems through ``motioncapture``).
The pose codec is ``firmware_model.wire.pose``, the zenoh session
``firmware_model.wire.zenoh_session``; ``hil.fly.children.spawn_bridge`` runs
``hil bridge`` as a child. See README.md here for the two-machine lab set-up.
"""
