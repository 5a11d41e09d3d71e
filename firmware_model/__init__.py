"""Emulated flight stacks and vehicles.

- ``crazyflie``: the Crazyflie 2.x flight stack (dynamics, controllers, mixer, estimate, params).
- ``px4``: the PX4-like MAVLink vehicle around it (commander, handlers, telemetry, params, signing, links).
- ``wire``: conventions shared with the host and the bridge (frames, PX4 modes, zenoh session).
"""
