"""Shared test set-up: a non-interactive plotting backend for every test process."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
