"""Run the benchmarks: every `bench/bench_*.py` module's ``main(argv)``, or those named on the command line."""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time

import bench


def main(argv: list[str]) -> int:
    names = sorted(i.name for i in pkgutil.iter_modules(bench.__path__) if i.name.startswith("bench_"))
    wanted = [a for a in argv if not a.startswith("-")]
    if wanted:
        unknown = [w for w in wanted if f"bench_{w}" not in names and w not in names]
        if unknown:
            sys.stderr.write(f"error: unknown benchmark {unknown[0]!r}; have: {', '.join(n[6:] for n in names)}\n")
            return 2
        names = [n for n in names if n in wanted or n[6:] in wanted]
    for name in names:
        print(f"\n== {name[6:]} ==", flush=True)
        start = time.perf_counter()
        importlib.import_module(f"bench.{name}").main([a for a in argv if a.startswith("-")])
        print(f"({name[6:]}: {time.perf_counter() - start:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
