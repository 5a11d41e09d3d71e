"""One `hil fly` run around the session: the safety check, the child processes (emulator, bridge, gateway),
the outputs a run shows while it flies (session.mcap, the live view, the zenoh setpoint key), the mocap feed,
telemetry.csv, the progress line, the lag switch and fly's tracking extras.

May import: hil.session, hil.vehicle, hil.replay, hil.inputs, hil.batch (identifying a run's response),
hil.scoring, hil.rundir, hil.view, safety, firmware_model, trajectories. Nothing imports hil.fly but the CLI.
"""
