"""The PX4-like MAVLink vehicle: PX4's commander reduced to a lab quadrotor, its message handlers, telemetry, parameters, signing and UDP links."""
