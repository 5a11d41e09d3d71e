"""The run directory (docs/CONTRACT.md): its files (flight.csv, metrics.json, feasible.csv), report.md,
params.json, session.mcap, and the paper's figures.

May import: hil.scoring, firmware_model, safety, trajectories.
"""
