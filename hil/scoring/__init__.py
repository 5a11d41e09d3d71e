"""Tracking scores as the paper defines them: MSE per axis, the DTW minimum-path distance (C kernel and the
batch path's compiled one), lag.

May import: numpy, dtaidistance, numba; nothing of the project but trajectories.
"""
