"""The vehicle as the host sees it: the ``Vehicle`` interface and its neutral ``FlightMode``, autopilot
dialects, the MAVLink client (connection, receive thread, commands, setpoints at their deadline) and the tlog.

May import: firmware_model.wire, safety, trajectories. Nothing else of hil: everything above talks to a
vehicle through ``interface.Vehicle``.
"""
