"""What is flown: the one setpoint pipeline (``plan``: trajectory -> smooth -> place -> guard), the vehicle's
identified response and delay, and setpoints that anticipate it (``tracking``).

May import: hil.inputs, hil.rundir, hil.scoring, safety, firmware_model, trajectories.
"""
