"""`hil gateway`: a PX4-like MAVLink vehicle (firmware_model.px4) whose flight stack is a Crazyflie reached through
cflib."""
