"""One flight session on one vehicle: the state machine of `hil fly` (``session.Session``), its preflight
checks, the landing, how it ends (``outcome``) and the deadline scheduler on the vehicle's clock.

May import: hil.vehicle, hil.replay (the ``Plan`` it flies), safety, firmware_model.wire, trajectories.
"""
