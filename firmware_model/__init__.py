"""Emulated flight stacks and vehicles.

- ``crazyflie``: the Crazyflie 2.x flight stack (dynamics, controllers, mixer, estimate, params).
- ``px4``: the PX4-like MAVLink vehicle around it (a socket-free core, handlers, the wall-clock loop, links).
- ``wire``: conventions shared with the host and the bridge (frames, MAVLink numbers, PX4 modes, ports, codecs,
  vehicle URLs, zenoh session).
- ``options``: the configuration choices (controller, mocap mode) as StrEnums.
"""
