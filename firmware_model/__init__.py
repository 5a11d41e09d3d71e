"""Emulated Crazyflie 2.x flight stack: dynamics, firmware controllers, mixer, and a PX4-like MAVLink vehicle."""
