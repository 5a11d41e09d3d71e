"""Where batch work runs (`campaign`, `tune`): local worker processes, or a Dask distributed scheduler.

    --executor local             a pool of forked processes on this machine (default)
    --executor dask://HOST:PORT  the workers of a running Dask distributed scheduler

Both run ``fn(item)`` for a list of picklable items and hand the results back
in item order, so a campaign or a tuning study gives the same numbers on
either. Work goes out in chunks (``chunk`` items per task), so a worker
process runs many items with its compiled kernels and cached inputs warm,
and the per-task overhead (pickling, scheduling) is paid once per chunk.

- local: ``jobs`` processes forked once, after ``warm`` ran in the parent
  (imports, numba kernels loaded), and reused for every ``map`` until
  ``close``; a tuning study's many batches never pay a start-up again.
- dask: the items are shipped to the scheduler (cloudpickle; the workers must
  import this project: same code, on their PYTHONPATH), ``warm`` runs once
  on every worker, and a task whose worker dies is rerun elsewhere by the
  scheduler (Dask's ``allowed-failures``), so a killed worker loses no
  result. Workers write nothing to this machine's disk: callers that make
  files must return them (``shares_filesystem`` is False).

``fn`` must not raise for a bad item (return an error value instead); an
exception escaping it, or a worker process that died, becomes ``WorkerError``.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import re
import socket
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from trajectories.errors import InputError

_DASK = re.compile(r"^dask://(?P<host>[^:/\s]+):(?P<port>\d{1,5})$")
MAX_HOST_CHARS = 253  # RFC 1035: a host name is at most 253 characters, each dot-separated label at most 63
CONNECT_TIMEOUT_S = 10.0  # s to reach a Dask scheduler before giving up (exit 2)


@dataclass(frozen=True)
class WorkerError:
    """An item whose task failed outside ``fn``'s own error handling (worker died, bug)."""

    message: str


def _run_chunk(fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
    return [fn(item) for item in items]


def _chunks(n: int, chunk: int) -> list[range]:
    chunk = max(1, int(chunk))
    return [range(i, min(n, i + chunk)) for i in range(0, n, chunk)]


def default_jobs() -> int:
    """Return the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


class _Done:
    """A finished result with a future's face (the in-process path)."""

    def __init__(self, value: Any) -> None:
        self.value = value

    def result(self) -> Any:
        return self.value


def _local_completed(futures: Sequence[Any]) -> Iterator[Any]:
    real = [f for f in futures if isinstance(f, Future)]
    yield from (f for f in futures if not isinstance(f, Future))
    pending = set(real)
    while pending:
        done, pending = wait(pending, return_when=FIRST_COMPLETED)
        yield from done


class Pending:
    """Work sent to an executor: ``results()`` waits for it and returns the results in item order."""

    def __init__(self, n: int, parts: list[tuple[range, Any]], as_completed: Callable[[Sequence[Any]], Any]) -> None:
        self.n = n
        self._parts = parts
        self._as_completed = as_completed

    def results(self, on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
        """Wait for every item; ``on_result(index, result)`` is called as each chunk finishes."""
        out: list[Any] = [None] * self.n
        where = {f: r for r, f in self._parts}  # futures hash by identity (local) or by task key (dask)
        for fut in self._as_completed([f for _, f in self._parts]):
            r = where[fut]
            try:
                values = fut.result()
            except Exception as exc:  # the worker died (killed, out of memory) or fn raised
                values = [WorkerError(f"worker failed: {type(exc).__name__}: {exc}")] * len(r)
            for k, v in zip(r, values, strict=True):
                out[k] = v
                if on_result:
                    on_result(k, v)
        return out


class LocalExecutor:
    """Forked worker processes on this machine, started on first use and reused until ``close``."""

    shares_filesystem = True

    def __init__(self, jobs: int | None = None, warm: Callable[[], None] | None = None) -> None:
        self.jobs = jobs or default_jobs()
        self.warm = warm
        self._pool: ProcessPoolExecutor | None = None
        self.name = f"local ({self.jobs} process{'es' if self.jobs != 1 else ''})"

    @property
    def workers(self) -> int:
        """Number of items that run at once."""
        return self.jobs

    def _ensure_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            if self.warm is not None:
                self.warm()
            # fork, explicitly (Python 3.14 defaults to forkserver): the workers inherit the
            # warmed pipeline; spawn-style starts would import everything and load the kernels again.
            ctx = multiprocessing.get_context("fork")
            self._pool = ProcessPoolExecutor(max_workers=self.jobs, mp_context=ctx)
        return self._pool

    def start(self, fn: Callable[[Any], Any], items: Sequence[Any], chunk: int = 1) -> Pending:
        """Send ``fn`` over ``items`` to the workers now; the returned Pending gives the results."""
        items = list(items)
        if self.jobs <= 1:
            if self.warm is not None:
                self.warm()
                self.warm = None
            return Pending(len(items), [(r, _Done(_run_chunk(fn, [items[k] for k in r])))
                                        for r in _chunks(len(items), chunk)], as_completed=_local_completed)
        pool = self._ensure_pool()
        return Pending(len(items), [(r, pool.submit(_run_chunk, fn, [items[k] for k in r]))
                                    for r in _chunks(len(items), chunk)], as_completed=_local_completed)

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any], chunk: int = 1,
            on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
        """Return ``[fn(i) for i in items]`` computed on the workers; ``on_result(index, result)`` as each finishes."""
        return self.start(fn, items, chunk).results(on_result)

    def close(self) -> None:
        """Stop the worker processes."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> "LocalExecutor":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class DaskExecutor:
    """The workers of a running Dask distributed scheduler at ``address`` (tcp://HOST:PORT)."""

    shares_filesystem = False

    def __init__(self, address: str, warm: Callable[[], None] | None = None, retries: int = 2) -> None:
        try:
            from distributed import Client  # lazy: dask.distributed (optional extra), only when this runs
        except ImportError:  # pragma: no cover - a dependency of the package
            raise InputError("--executor dask://: the 'distributed' package is not installed") from None
        self.address = address
        self.retries = retries
        _probe(address)
        try:
            self._client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--executor dask://{address.removeprefix('tcp://')}: cannot reach the Dask scheduler: "
                             f"{exc}") from None
        self.name = f"dask {address}"
        if warm is not None:
            self._client.run(warm)  # every current worker: imports and kernels loaded once

    @property
    def workers(self) -> int:
        """Number of items that run at once: the workers' threads."""
        return max(1, sum(self._client.nthreads().values()))

    def start(self, fn: Callable[[Any], Any], items: Sequence[Any], chunk: int = 1) -> Pending:
        """Submit ``fn`` over ``items`` to the scheduler now; the returned Pending gives the results."""
        from distributed import as_completed  # lazy: dask.distributed (optional extra), only when this runs

        items = list(items)
        return Pending(len(items), [(r, self._client.submit(_run_chunk, fn, [items[k] for k in r], pure=False,
                                                           retries=self.retries))
                                    for r in _chunks(len(items), chunk)],
                       as_completed=functools.partial(as_completed, loop=self._client.loop))

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any], chunk: int = 1,
            on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
        """Return ``[fn(i) for i in items]`` computed on the Dask workers, in item order."""
        return self.start(fn, items, chunk).results(on_result)

    def close(self) -> None:
        """Disconnect from the scheduler (the scheduler and workers keep running)."""
        self._client.close()

    def __enter__(self) -> "DaskExecutor":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _probe(address: str) -> None:
    # A refused or unroutable address fails here at once, rather than after the client's connect timeout.
    host, port = address.removeprefix("tcp://").rsplit(":", 1)
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except (OSError, UnicodeError) as exc:  # UnicodeError: a name the resolver's IDNA codec refuses
        raise InputError(f"--executor dask://{host}:{port}: cannot reach the Dask scheduler: "
                         f"{getattr(exc, 'strerror', None) or exc}") from None


Executor = LocalExecutor | DaskExecutor


def parse_executor(spec: str | None) -> str | None:
    """Return None for local, or the tcp:// address of ``dask://HOST:PORT``; InputError otherwise."""
    if spec is None or spec == "local":
        return None
    m = _DASK.match(spec)
    if not m or not 0 < int(m.group("port")) < 65536:
        shown = spec if len(spec) <= 80 else f"{spec[:77]}..."
        raise InputError(f"--executor: expected 'local' or 'dask://HOST:PORT', got {shown!r}")
    host = m.group("host")
    if len(host) > MAX_HOST_CHARS or any(not 0 < len(label) <= 63 for label in host.split(".")):
        raise InputError(f"--executor: the host of dask://HOST:PORT must be a name of at most {MAX_HOST_CHARS} "
                         f"characters, dot-separated labels of 1-63 (got {len(host)} characters)")
    return f"tcp://{host}:{int(m.group('port'))}"


def open_executor(spec: str | None, jobs: int | None = None, warm: Callable[[], None] | None = None) -> Executor:
    """Return the executor named by ``spec`` ("local" or None, or "dask://HOST:PORT"), ready to ``map``."""
    address = parse_executor(spec)
    if address is None:
        return LocalExecutor(jobs, warm)
    return DaskExecutor(address, warm)
