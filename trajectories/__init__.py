"""Infant ankle trajectories: the type, the CSV v1 format, importers, the bundled (synthetic) dataset, smoothing."""

from __future__ import annotations

import os

from trajectories.errors import FlightAborted, InputError, KickflightError, SafetyRefusal
from trajectories.trajectory import Trajectory

__all__ = ["Trajectory", "KickflightError", "InputError", "SafetyRefusal", "FlightAborted", "load_trajectory"]


def load_trajectory(spec: str) -> Trajectory:
    """Return the trajectory named by ``spec``: a bundled trial id (``"S2-T4"``) or a CSV v1 path.

    Raises
    ------
    InputError
        ``spec`` is neither a bundled id nor an existing file, or the file is malformed.
    """
    # lazy: every CLI command imports trajectories.errors, which runs this __init__; numpy only when loading
    from trajectories import csvio, dataset

    spec = str(spec)
    if spec in dataset.bundled_ids():
        return dataset.load_bundled(spec)
    if os.path.exists(spec):
        return csvio.read_csv(spec)
    looks_like_path = os.sep in spec or spec.lower().endswith(".csv")
    what = "no such file" if looks_like_path else "not a bundled trial id and no such file"
    ids = dataset.bundled_ids()
    raise InputError(f"{spec}: {what} (bundled synthetic trials: {ids[0]} ... {ids[-1]}; `hil trajectories list` shows "
                     f"all {len(ids)})")
