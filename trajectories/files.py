"""Reading a user's input file safely: regular files only, with a size cap, never a hang.

Every file a user names (trajectory CSV, import source, lab profile, signing
key, zenoh config, GAINS.toml, CORRECTION.csv, and the run directory files
`hil report` and `hil learn --runs` read) is read through `read_input_file`
(`read_input_text` for UTF-8 text). A FIFO would block the
reader forever and a device (``/dev/zero``) would exhaust memory, so only
regular files are read: the file is opened with ``O_NONBLOCK`` (opening a
FIFO without a writer must not block either), checked with ``fstat`` on the
opened descriptor (no race between the check and the read), and read up to
the cap plus one byte, so a file that grows while read is refused too.
"""

from __future__ import annotations

import json
import os
import stat
import tempfile
from typing import Any

from trajectories.errors import InputError

MIB = 1 << 20
# A kickflight trajectory row is ~30 bytes: 2 MiB is ~70,000 rows, 39 min at 30 fps (5 min at
# 240 fps), far beyond a kick trial (the bundled ones are 10-160 s). The cap is what `hil check`
# can afford: the CSV reader takes 64 MiB in ~2 s, but smoothing and the guard cost ~0.2 ms per
# row, so a 64 MiB file took 278 s; 4 MiB took 26 s, 2 MiB takes ~13 s on a loaded 2-core machine.
MAX_TRAJECTORY_BYTES = 2 * MIB
MAX_SMALL_FILE_BYTES = 1 * MIB  # lab profile, zenoh config, signing key, GAINS.toml: hand-written files
# flight.csv, metrics.json, params.json of a run directory: one flight.csv row (~80 bytes) per setpoint of the
# largest trajectory accepted (~70,000 rows), with room to spare
MAX_RUN_FILE_BYTES = 16 * MIB


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _too_large(size: int, max_bytes: int) -> str:
    """Say how much larger ``size`` is than ``max_bytes``: in MiB, or in bytes when MiB to one decimal hides it."""
    if round(size / MIB, 1) > max_bytes / MIB:
        return f"{size / MIB:.1f} MiB is larger than the {max_bytes / MIB:g} MiB accepted"
    return f"{size} bytes is larger than the {max_bytes} bytes ({max_bytes / MIB:g} MiB) accepted"


def read_input_file(path: str | os.PathLike[str], what: str, max_bytes: int = MAX_SMALL_FILE_BYTES) -> bytes:
    """Return the bytes of the regular file ``path`` (at most ``max_bytes``).

    Raises
    ------
    InputError
        ``PATH: ...`` naming ``what`` the file should have been: missing,
        unreadable, not a regular file (FIFO, device, socket, directory),
        or larger than ``max_bytes``.
    """
    name = os.fspath(path)
    try:
        fd = os.open(name, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise InputError(f"{name}: cannot read {what}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{name}: {what}: is a directory; only regular files are read") from None
    except OSError as exc:
        raise InputError(f"{name}: cannot read {what}: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InputError(f"{name}: {what}: is {_kind(st.st_mode)}; only regular files are read")
        if st.st_size > max_bytes:
            raise InputError(f"{name}: {what}: {_too_large(st.st_size, max_bytes)}")
        chunks = []
        left = max_bytes + 1
        while left > 0:
            chunk = os.read(fd, min(left, 8 * MIB))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
    except OSError as exc:
        raise InputError(f"{name}: cannot read {what}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) > max_bytes:
        raise InputError(f"{name}: {what}: grew beyond the {max_bytes / MIB:g} MiB accepted while being read")
    return data


def read_input_text(path: str | os.PathLike[str], what: str, max_bytes: int = MAX_SMALL_FILE_BYTES) -> str:
    """Return the UTF-8 text of the regular file ``path`` (`read_input_file`); InputError naming it if not text."""
    data = read_input_file(path, what, max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{os.fspath(path)}: {what}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def read_input_json(path: str | os.PathLike[str], what: str, max_bytes: int = MAX_SMALL_FILE_BYTES) -> Any:
    """Return the JSON document in the regular file ``path``; InputError naming it (and the line) otherwise."""
    text = read_input_text(path, what, max_bytes)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{os.fspath(path)} line {exc.lineno}: not valid JSON: {exc.msg}") from None
    except RecursionError:
        raise InputError(f"{os.fspath(path)}: not valid JSON: nested too deeply") from None


def prepare_output_dir(path: str | os.PathLike[str], option: str, what: str = "run directory") -> None:
    """Create directory ``path`` (with parents) and prove it writable, before anything starts.

    A directory that exists but cannot be written (read-only mount, permissions) would otherwise
    fail half-way, after a flight started; here it is one ``InputError`` naming ``option`` (exit 2).
    """
    name = os.fspath(path)
    try:
        _make_writable_dir(name)
    except OSError as exc:
        raise InputError(f"{option} {name}: cannot write the {what} there: {exc.strerror or exc}") from None


def _make_writable_dir(name: str) -> None:
    """Create directory ``name`` (with parents) and write and remove a probe file in it; OSError if it cannot."""
    os.makedirs(name, exist_ok=True)
    fd, probe = tempfile.mkstemp(prefix=".kickflight-probe-", dir=name)
    os.close(fd)
    os.unlink(probe)


def prepare_output_file(path: str | os.PathLike[str], option: str, what: str) -> None:
    """Prove the file ``path`` can be written (its directory made, with parents), before the work that fills it.

    A directory, a device or a read-only place named as an output would otherwise fail only when
    the result is written, after minutes of learning or tuning; here it is one ``InputError``
    naming ``option`` (exit 2). An existing regular file is replaced later, atomically.
    """
    name = os.fspath(path)
    try:
        st = os.stat(name)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise InputError(f"{option} {name}: cannot write the {what} there: {exc.strerror or exc}") from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise InputError(f"{option} {name}: is {_kind(st.st_mode)}; the {what} is written to a file")
    try:
        _make_writable_dir(os.path.dirname(os.path.abspath(name)))
    except OSError as exc:
        raise InputError(f"{option} {name}: cannot write the {what} there: {exc.strerror or exc}") from None


def abandon_after_write_error(fh: object, name: str, exc: OSError) -> str:
    """Close ``fh`` whose write failed (a full disk), keeping what reached the disk; return ``NAME: reason``.

    Its buffer cannot be flushed: closing fails again but releases the descriptor, so the failure is
    said once, by the caller, and no thread dies of it.
    """
    try:
        fh.close()  # type: ignore[attr-defined]
    except OSError:
        pass
    return f"{name}: {exc.strerror or exc}"
