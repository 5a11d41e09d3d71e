"""The host: CLI, session runner, MAVLink client, recorder, metrics and reports."""

__version__ = "0.1.0"
