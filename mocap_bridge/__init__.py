"""Motion capture: sources -> zenoh -> Kalman filter -> vehicle (MAVLink) and recorder (zenoh)."""
