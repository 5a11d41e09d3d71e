"""`hil` command line: parses arguments, dispatches to `hil.commands.*`, maps errors to exit codes.

Each subcommand is one module in `hil/commands/` exposing ``ORDER`` (its
place in `hil --help`) and ``register(subparsers)``, which adds its parser
and sets ``func=run``. Modules import their heavy dependencies inside
``run`` so that `hil --help` and argument errors stay fast.

Every failure a user can cause ends as one ``error: ...`` line on stderr and
the exit code of ``docs/CONTRACT.md``: 0 done, 1 aborted, 2 bad input or
usage, 3 refused by the safety check.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
from typing import Sequence

import hil.commands
from hil import __version__
from trajectories.errors import EXIT_ABORTED, EXIT_USAGE, KickflightError


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one `error:` line and exit 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"error: {self.prog}: {message}\n")
        raise SystemExit(EXIT_USAGE)


def build_parser() -> argparse.ArgumentParser:
    """Return the full `hil` parser with every subcommand registered."""
    parser = _Parser(
        prog="hil",
        description="kickflight: replay infant kicking trajectories on an emulated or real quadrotor.",
    )
    parser.add_argument("--version", action="version", version=f"kickflight {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    modules = [
        importlib.import_module(f"hil.commands.{info.name}")
        for info in pkgutil.iter_modules(hil.commands.__path__)
        if not info.name.startswith("_")
    ]
    for module in sorted(modules, key=lambda m: getattr(m, "ORDER", 100)):
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run `hil` with ``argv`` (default: sys.argv[1:]) and return the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error (its one line already on stderr), or --help / --version
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    try:
        return int(args.func(args) or 0)
    except KickflightError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return exc.exit_code
    except KeyboardInterrupt:
        sys.stderr.write("error: interrupted\n")
        return EXIT_ABORTED
    except BrokenPipeError:
        return 0
    except Exception as exc:  # a bug of ours: still one line, the traceback on request
        if os.environ.get("KICKFLIGHT_DEBUG"):
            raise
        sys.stderr.write(f"error: internal error: {type(exc).__name__}: {exc} (set KICKFLIGHT_DEBUG=1 for the "
                         "traceback)\n")
        return EXIT_ABORTED
