"""The one exception family a user can cause, and the exit code each maps to.

It lives in the foundation package because every other package (safety,
firmware_model, mocap_bridge, hil) may import ``trajectories`` but not each
other in every direction; the CLI (``hil.cli``) is the one place that turns
these into ``error: ...`` lines and exit codes (``docs/CONTRACT.md``).
"""

from __future__ import annotations

import enum
from typing import TypeVar

E = TypeVar("E", bound=enum.Enum)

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


def parse_choice(kind: type[E], value: object, where: str, what: str | None = None) -> E:
    """Return the member of the ``StrEnum`` ``kind`` named ``value``; InputError naming ``where`` otherwise.

    The one validation of a configuration choice (controller, mocap mode,
    failsafe action, run mode) where it enters; the message lists the choices.
    """
    if isinstance(value, kind):
        return value
    try:
        return kind(value)
    except ValueError:
        noun = what or kind.__name__.lower()
        raise InputError(f"{where}: unknown {noun} {value!r} (have: {', '.join(values(kind))})") from None


def values(kind: type[enum.Enum]) -> tuple[str, ...]:
    """Return the values of the ``StrEnum`` ``kind`` in declaration order (argparse ``choices``)."""
    return tuple(member.value for member in kind)
