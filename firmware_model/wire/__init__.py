"""Wire rules every package shares (host, vehicle, bridge): frames, PX4 modes and type masks, the zenoh session."""
