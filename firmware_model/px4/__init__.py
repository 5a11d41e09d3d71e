"""The PX4-like MAVLink vehicle: ``core`` (socket-free: PX4's commander, parameters, a ``stack.FlightStack``),
``handlers`` (the MAVLink answers, on the core), ``vehicle`` (the wall-clock loop and UDP ``link``s), telemetry,
params, signing."""
