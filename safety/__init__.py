"""Safety layer: lab profile, geofence, setpoint guard, envelope check, runtime monitors."""
