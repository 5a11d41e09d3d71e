"""Wire rules every package shares (host, vehicle, bridge), one owner each: ``frames`` (z-up <-> NED, Euler,
rotations), ``mavlink`` (MAVLink's numbers and type masks), ``px4`` (PX4 custom modes), ``ports`` (instance N's
ports), ``pose`` and ``statustext`` (codecs), ``ready`` (a child's ready line), ``vehicle_url`` (``--vehicle``),
``zenoh_session``."""
