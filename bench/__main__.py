"""Run the benchmarks: every `bench/bench_*.py` module's ``main(argv)``, or those named on the command line.

    python -m bench [NAME ...] [--check] [module flags such as --quick]

Each module prints its figures beside a baseline and records its targets
(``bench.target``). With ``--check`` the run ends with the list of targets and
exits 1 when one was missed (2 for an unknown benchmark name).
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time
from types import ModuleType
from typing import Sequence

import bench

EXIT_MISSED = 1
EXIT_USAGE = 2


def discover() -> dict[str, str]:
    """Return benchmark short name -> module name, for every ``bench/bench_*.py``."""
    names = sorted(i.name for i in pkgutil.iter_modules(bench.__path__) if i.name.startswith("bench_"))
    return {n[len("bench_"):]: f"bench.{n}" for n in names}


def run(modules: Sequence[tuple[str, ModuleType]], flags: list[str], check: bool) -> int:
    """Run each module's ``main(flags)``; return the exit code (1 with ``check`` when a target was missed)."""
    bench.clear()
    for short, module in modules:
        print(f"\n== {short} ==", flush=True)
        start = time.perf_counter()
        module.main(flags)
        print(f"({short}: {time.perf_counter() - start:.1f} s)", flush=True)
    if not check:
        return 0
    results = bench.recorded()
    missed = [t for t in results if not t.met]
    print(f"\n== check: {len(results)} targets, {len(missed)} missed ==")
    for t in results:
        print(f"  {t.line()}")
    return EXIT_MISSED if missed else 0


def main(argv: list[str]) -> int:
    """Run `python -m bench` with ``argv``; return the exit code."""
    known = discover()
    wanted = [a for a in argv if not a.startswith("-")]
    flags = [a for a in argv if a.startswith("-") and a != "--check"]
    unknown = [w for w in wanted if w not in known and w.removeprefix("bench_") not in known]
    if unknown:
        sys.stderr.write(f"error: unknown benchmark {unknown[0]!r}; have: {', '.join(known)}\n")
        return EXIT_USAGE
    shorts = [w.removeprefix("bench_") for w in wanted] or list(known)
    modules = [(s, importlib.import_module(known[s])) for s in shorts]
    return run(modules, flags, "--check" in argv)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
