"""Infant ankle trajectories: the type, the CSV v1 format, importers, the bundled (synthetic) dataset, smoothing."""

from trajectories.errors import FlightAborted, InputError, KickflightError, SafetyRefusal
from trajectories.trajectory import Trajectory

__all__ = ["Trajectory", "KickflightError", "InputError", "SafetyRefusal", "FlightAborted"]
