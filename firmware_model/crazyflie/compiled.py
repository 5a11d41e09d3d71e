"""The numba decorators of the 1 kHz loop: compiled without reference counting (kernel.py says why), cached or not.

numba's type stubs leave out its private ``_nrt`` flag, so the two decorators are declared here once, typed as
returning the function they compile (a numba dispatcher is called as the function it wraps).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar, cast

from numba import njit

F = TypeVar("F", bound=Callable[..., object])


def cached_kernel(fn: F) -> F:
    """Return ``fn`` compiled, without reference counting, with numba's disk cache (a fresh process loads it)."""
    return cast(F, njit(cache=True, _nrt=False)(fn))  # type: ignore[call-overload]


def kernel(fn: F) -> F:
    """Return ``fn`` compiled without reference counting, not cached (it takes a function-typed argument)."""
    return cast(F, njit(_nrt=False)(fn))  # type: ignore[call-overload]
