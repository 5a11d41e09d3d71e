"""Reading a user's input file safely: regular files only, with a size cap, never a hang.

Every file a user names (trajectory CSV, import source, lab profile, signing
key, zenoh config) is read through `read_input_file`. A FIFO would block the
reader forever and a device (``/dev/zero``) would exhaust memory, so only
regular files are read: the file is opened with ``O_NONBLOCK`` (opening a
FIFO without a writer must not block either), checked with ``fstat`` on the
opened descriptor (no race between the check and the read), and read up to
the cap plus one byte, so a file that grows while read is refused too.
"""

from __future__ import annotations

import os
import stat
import tempfile

from trajectories.errors import InputError

MIB = 1 << 20
# A kickflight trajectory row is ~30 bytes: 2 MiB is ~70,000 rows, 39 min at 30 fps (5 min at
# 240 fps), far beyond a kick trial (the bundled ones are 10-160 s). The cap is what `hil check`
# can afford: the CSV reader takes 64 MiB in ~2 s, but smoothing and the guard cost ~0.2 ms per
# row, so a 64 MiB file took 278 s; 4 MiB took 26 s, 2 MiB takes ~13 s on a loaded 2-core machine.
MAX_TRAJECTORY_BYTES = 2 * MIB
MAX_SMALL_FILE_BYTES = 1 * MIB  # lab profile, zenoh config, signing key: hand-written files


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
            raise InputError(f"{name}: {what}: {st.st_size / MIB:.1f} MiB is larger than the {max_bytes / MIB:g} MiB "
                             "accepted")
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


def prepare_output_dir(path: str | os.PathLike[str], option: str, what: str = "run directory") -> None:
    """Create directory ``path`` (with parents) and prove it writable, before anything starts.

    A directory that exists but cannot be written (read-only mount, permissions) would otherwise
    fail half-way, after a flight started; here it is one ``InputError`` naming ``option`` (exit 2).
    """
    name = os.fspath(path)
    try:
        os.makedirs(name, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".kickflight-probe-", dir=name)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"{option} {name}: cannot write the {what} there: {exc.strerror or exc}") from None
