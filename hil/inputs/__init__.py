"""The user's files that change what is flown: GAINS.toml (gains by the firmware's parameter names) and
CORRECTION.csv (learned setpoint corrections), each read and bounded in one place for every command.

May import: hil.rundir (atomic writes), firmware_model, trajectories.
"""
