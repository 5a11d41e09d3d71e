"""Waiting on MAVSDK's (native, asyncio) answers in tests: a condition with a bound, never a bare sleep."""

from __future__ import annotations

import asyncio
import time

from emulate_harness import start_emulator


async def until(predicate, timeout_wall: float, what: str, poll: float = 0.02):
    """Return the first true value of ``await predicate()`` within ``timeout_wall`` s; AssertionError naming
    ``what`` otherwise."""
    deadline = time.monotonic() + timeout_wall
    while time.monotonic() < deadline:
        value = await predicate()
        if value:
            return value
        await asyncio.sleep(poll)
    raise AssertionError(f"timed out waiting for {what}")


async def mode_is(telem, mode) -> bool:
    """Return True when MAVSDK's telemetry shows flight mode ``mode``."""
    return await telem.flight_mode() == mode


async def negate(fn) -> bool:
    """Return the negation of ``await fn()``."""
    return not await fn()


def fly_on_emulator(instance: int, fly, timeout_s: float, *args: str, speed: float):
    """Start `hil emulate` (instance, ARGS, --speed), return ``asyncio.run(fly(api_port))`` bounded by
    ``timeout_s``, and stop the emulator (it must exit 0)."""
    emu = start_emulator(instance, *args, speed=speed)
    try:
        return asyncio.run(asyncio.wait_for(fly(emu.api_port), timeout_s))
    finally:
        assert emu.stop() == 0
