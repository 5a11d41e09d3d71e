"""The one exception family a user can cause, and the exit code each maps to.

It lives in the foundation package because every other package (safety,
firmware_model, mocap_bridge, hil) may import ``trajectories`` but not each
other in every direction; the CLI (``hil.cli``) is the one place that turns
these into ``error: ...`` lines and exit codes (``docs/CONTRACT.md``).
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_ABORTED = 1  # flight aborted: failsafe, vehicle lost, runtime fault, Ctrl-C
EXIT_USAGE = 2  # bad input or usage
EXIT_REFUSED = 3  # refused by the safety check


class KickflightError(Exception):
    """Base of every error a user can cause; the message names the file, line or field."""

    exit_code: int = EXIT_ABORTED


class InputError(KickflightError):
    """Malformed file, profile, argument or option (exit 2)."""

    exit_code = EXIT_USAGE


class SafetyRefusal(KickflightError):
    """The safety check refused a trajectory or profile combination (exit 3)."""

    exit_code = EXIT_REFUSED


class FlightAborted(KickflightError):
    """A flight ended early: failsafe, vehicle lost, runtime fault, interrupt (exit 1)."""

    exit_code = EXIT_ABORTED
