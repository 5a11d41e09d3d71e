"""The batch path, without MAVLink: one in-process run (``simulate``), where runs go (``executor``: local
processes or Dask), the campaign, iterative learning, and `hil tune`.

May import: hil.replay, hil.inputs, hil.scoring, hil.rundir, safety, firmware_model, trajectories.
"""
