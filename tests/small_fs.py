"""Real small or read-only filesystems for tests of write failures (tmpfs mounts when root, else skip)."""

from __future__ import annotations

import contextlib
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest


@contextlib.contextmanager
def tmpfs(path: Path, *, size: str = "1m", read_only: bool = False) -> Iterator[Path]:
    """Yield ``path`` with a fresh tmpfs of ``size`` mounted on it (read-only if asked); skip when not root."""
    if os.geteuid() != 0:
        pytest.skip("needs root to mount a tmpfs (a real full or read-only filesystem)")
    path.mkdir(parents=True, exist_ok=True)
    opts = f"size={size}" + (",ro" if read_only else "")
    got = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "kickflight-test", str(path)], capture_output=True,
                         text=True)
    if got.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {got.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=True)
