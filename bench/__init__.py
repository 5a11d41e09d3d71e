"""Benchmarks (`python -m bench`): each `bench_*.py` prints its figures beside a baseline and records its targets.

A module states a target with ``target(name, value, limit, higher_is_better=...)``
where it prints the verdict; `python -m bench --check` exits 1 when any recorded
target was missed.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Target:
    """One figure against its target."""

    name: str  # what was measured, with its unit
    value: float
    limit: float
    higher_is_better: bool

    @property
    def met(self) -> bool:
        """Return True when ``value`` is on the right side of ``limit`` (a NaN never meets it)."""
        return self.value >= self.limit if self.higher_is_better else self.value <= self.limit

    def line(self) -> str:
        """Return ``name: value (target >= limit): met|MISSED``."""
        op = ">=" if self.higher_is_better else "<="
        return f"{self.name}: {self.value:.4g} (target {op} {self.limit:.4g}): {'met' if self.met else 'MISSED'}"


_RECORDED: list[Target] = []


def target(name: str, value: float, limit: float, *, higher_is_better: bool) -> bool:
    """Record ``value`` against ``limit``; return whether it is met (for the module's own table)."""
    t = Target(name, float(value), float(limit), higher_is_better)
    _RECORDED.append(t)
    return t.met


def recorded() -> list[Target]:
    """Return the targets recorded so far, oldest first."""
    return list(_RECORDED)


def clear() -> None:
    """Forget the recorded targets."""
    _RECORDED.clear()
