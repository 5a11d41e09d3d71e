"""Safety layer: lab profile, geofence, setpoint guard, envelope check, runtime monitors.

- `safety.profile`: the lab profile TOML -> `LabProfile` (refuses unknown keys and impossible values).
- `safety.placement`: a trajectory's (x, z) -> lab-frame (x, y, z) by the profile's origin and scale.
- `safety.geofence`: the fence box (`outer`) and the fence minus the margin (`inner`).
- `safety.guard`: `Guard`, the only road from a trajectory to a vehicle (`GuardedSetpoint`).
- `safety.envelope`: the pre-flight check behind `hil check` (verdict, violations, warnings).
- `safety.monitor`: `RuntimeMonitor`, the in-flight failsafe decisions (fence, mocap, link).

Nothing here imports `hil` or `firmware_model`; the vehicle's capabilities come in as a
`safety.envelope.VehicleEnvelope` built by the caller.
"""
