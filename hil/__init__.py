"""The host: CLI, session runner, MAVLink client, recorder, metrics and reports."""

__version__ = "0.2.0"  # the one version number: pyproject.toml reads it, docs/CONTRACT.md's changelog heads with it
