"""The emulated Crazyflie 2.x flight stack: 1 kHz dynamics, the firmware's controllers, mixer, commander watchdog and
estimate model.

Socket-free and clock-free: ``simulator.Simulator`` steps it, ``simulator.simulate_track`` runs a whole replay.
"""
