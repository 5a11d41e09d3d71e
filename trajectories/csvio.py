"""The kickflight trajectory CSV v1 format (``docs/CONTRACT.md``): strict reader, atomic writer.

Layout::

    # kickflight-trajectory v1
    # id: S2-T4
    # fps: 29.97
    # source: synthetic
    t,x,z
    0.000000,0.000000,0.000000
    0.033367,0.000412,-0.000150

The magic line comes first; then ``# key: value`` comment lines (metadata;
unknown keys are kept, a ``#`` line without ``key:`` is a free comment); then
the header ``t,x,z``; then at least two rows of finite numbers with ``t``
strictly increasing. Blank lines may only trail the file. Anything else is an
:class:`~trajectories.errors.InputError` whose message is ``FILE:LINE: what``.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
from pathlib import Path
import numpy as np

from trajectories.errors import InputError
from trajectories.trajectory import Trajectory

MAGIC = "# kickflight-trajectory v1"
HEADER = ("t", "x", "z")
POSITION_DECIMALS = 6  # metres: 1 micrometre, far below any digitization pixel
TIME_DECIMALS = 6  # seconds; more are used only if 6 would merge two samples
_MAX_TIME_DECIMALS = 12
_KEY = re.compile(r"^[A-Za-z0-9_.\-]+$")
_RESERVED = ("id", "fps", "source")


def _fail(path: str, line: int, what: str) -> InputError:
    return InputError(f"{path}:{line}: {what}")


def decode_text(data: bytes, path: str, what: str = "a kickflight trajectory CSV") -> str:
    """Return the UTF-8 text of ``data`` or raise naming the line of the first bad byte."""
    nul = data.find(b"\x00")
    if nul >= 0:
        raise _fail(path, data.count(b"\n", 0, nul) + 1, f"binary data (NUL byte); not {what}")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise _fail(path, line, f"not UTF-8 text (byte 0x{data[exc.start]:02x}); not {what}") from None
    return text[1:] if text.startswith("\ufeff") else text


def _number(cell: str, column: str, path: str, line: int) -> float:
    cell = cell.strip()
    try:
        value = float(cell)
    except ValueError:
        shown = cell if cell else "(empty)"
        raise _fail(path, line, f"column {column}: {shown!r} is not a number") from None
    if "_" in cell:  # float() accepts 1_000; a CSV should not
        raise _fail(path, line, f"column {column}: {cell!r} is not a number")
    if not math.isfinite(value):
        raise _fail(path, line, f"column {column}: non-finite value {cell!r}")
    return value


def parse_csv_text(text: str, path: str) -> Trajectory:
    """Return the Trajectory in CSV v1 ``text``; ``path`` names it in error messages.

    Raises
    ------
    InputError
        ``path:LINE: what`` for every departure from the format.
    """
    lines = text.split("\n")
    while lines and lines[-1].strip() == "":  # trailing blank lines (and the final newline) are fine
        lines.pop()
    if not lines:
        raise _fail(path, 1, "empty file; expected the line '# kickflight-trajectory v1'")
    lines = [ln[:-1] if ln.endswith("\r") else ln for ln in lines]
    if lines[0].strip() != MAGIC:
        shown = lines[0].strip()[:40]
        raise _fail(path, 1, f"expected '{MAGIC}' as the first line, got {shown!r}")

    meta: dict[str, str] = {}
    i = 1
    while i < len(lines) and lines[i].lstrip().startswith("#"):
        body = lines[i].lstrip()[1:].strip()
        key, sep, value = body.partition(":")
        key = key.strip()
        if sep and _KEY.match(key):
            if key in meta:
                raise _fail(path, i + 1, f"metadata key {key!r} given twice")
            meta[key] = value.strip()
        i += 1
    if i >= len(lines):
        raise _fail(path, i, "no header line 't,x,z' after the comment lines")
    header = tuple(c.strip() for c in lines[i].split(","))
    if header != HEADER:
        raise _fail(path, i + 1, f"header must be 't,x,z', got {lines[i].strip()[:60]!r}")
    header_line = i + 1
    rows = lines[i + 1 :]
    if not rows:
        raise _fail(path, header_line, "no data rows after the header; need at least 2")

    n = len(rows)
    t = np.empty(n)
    x = np.empty(n)
    z = np.empty(n)
    for k, row in enumerate(rows):
        line = header_line + 1 + k
        if row.strip() == "":
            raise _fail(path, line, "empty line inside the data rows")
        if row.lstrip().startswith("#"):
            raise _fail(path, line, "comment line after the header; metadata goes before 't,x,z'")
        cells = row.split(",")
        if len(cells) != 3:
            raise _fail(path, line, f"expected 3 columns (t,x,z), got {len(cells)}")
        t[k] = _number(cells[0], "t", path, line)
        x[k] = _number(cells[1], "x", path, line)
        z[k] = _number(cells[2], "z", path, line)
        if k and t[k] <= t[k - 1]:
            raise _fail(path, line, f"t={cells[0].strip()} is not after the previous t={rows[k - 1].split(',')[0].strip()}; t must strictly increase")
    if n < 2:
        raise _fail(path, header_line + 1, "only 1 data row; need at least 2")

    if "fps" in meta:
        try:
            fps = float(meta["fps"])
        except ValueError:
            fps = float("nan")
        if not (math.isfinite(fps) and fps > 0):
            raise _fail(path, _meta_line(lines, "fps"), f"fps: {meta['fps']!r} is not a positive number")
    else:  # a hand-written file: the median frame interval is the honest guess
        fps = float(1.0 / np.median(np.diff(t)))
    traj_id = meta.get("id") or Path(path).stem
    source = meta.get("source") or "file"
    extra = {k: v for k, v in meta.items() if k not in _RESERVED}
    return Trajectory(t=t, x=x, z=z, fps=fps, id=traj_id, source=source, metadata=extra)


def _meta_line(lines: list[str], key: str) -> int:
    for k, ln in enumerate(lines):
        if re.match(rf"^\s*#\s*{re.escape(key)}\s*:", ln):
            return k + 1
    return 1


def read_csv(path: str | os.PathLike[str]) -> Trajectory:
    """Return the Trajectory stored in the CSV v1 file at ``path``.

    Raises
    ------
    InputError
        The file is missing, unreadable or malformed (message ``FILE:LINE: what``).
    """
    name = str(path)
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError(f"{name}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{name}: is a directory, not a trajectory CSV") from None
    except OSError as exc:
        raise InputError(f"{name}: cannot read: {exc.strerror}") from None
    return parse_csv_text(decode_text(data, name), name)


def _time_decimals(t: np.ndarray) -> int:
    """Return the fewest decimals >= 6 at which the written t stays strictly increasing."""
    for d in range(TIME_DECIMALS, _MAX_TIME_DECIMALS + 1):
        if np.all(np.diff(np.round(t, d)) > 0):
            return d
    raise InputError(f"t: samples closer than 1e-{_MAX_TIME_DECIMALS} s cannot be written")


def _pos(value: float) -> str:
    text = f"{value:.{POSITION_DECIMALS}f}"
    # "-0.000000" is 0: one spelling keeps regeneration byte-stable
    return text[1:] if text == "-0." + "0" * POSITION_DECIMALS else text


def _format_fps(fps: float) -> str:
    return format(float(fps), ".10g")


def _clean_value(key: str, value: str) -> str:
    value = str(value)
    if "\n" in value or "\r" in value:
        raise InputError(f"metadata {key}: value must be one line")
    return value.strip()


def format_csv(traj: Trajectory) -> str:
    """Return ``traj`` as CSV v1 text (positions in 6 decimals, t in >= 6)."""
    if traj.n < 2:
        raise InputError(f"{traj.id}: a trajectory needs at least 2 samples")
    if not (np.all(np.isfinite(traj.t)) and np.all(np.isfinite(traj.x)) and np.all(np.isfinite(traj.z))):
        raise InputError(f"{traj.id}: non-finite sample; refusing to write")
    if np.any(np.diff(traj.t) <= 0):
        raise InputError(f"{traj.id}: t must strictly increase")
    head = [MAGIC, f"# id: {_clean_value('id', traj.id)}", f"# fps: {_format_fps(traj.fps)}", f"# source: {_clean_value('source', traj.source)}"]
    for key, value in traj.metadata.items():
        if not _KEY.match(key) or key in _RESERVED:
            raise InputError(f"metadata key {key!r}: must be letters, digits, '_', '.', '-' and not id/fps/source")
        head.append(f"# {key}: {_clean_value(key, value)}")
    head.append(",".join(HEADER))
    td = _time_decimals(traj.t)
    tf = f"{{:.{td}f}}".format
    body = [f"{tf(a)},{_pos(b)},{_pos(c)}" for a, b, c in zip(traj.t.tolist(), traj.x.tolist(), traj.z.tolist())]
    return "\n".join(head + body) + "\n"


def write_text_atomic(path: str | os.PathLike[str], text: str | bytes) -> None:
    """Write ``text`` to ``path`` via a temporary file + ``os.replace`` (never a half file)."""
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise InputError(f"{target}: cannot write: {exc.strerror}") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(text.encode("utf-8") if isinstance(text, str) else text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; a data file is world-readable like any other
        os.replace(tmp, target)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise InputError(f"{target}: cannot write: {exc.strerror}") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_csv(traj: Trajectory, path: str | os.PathLike[str]) -> None:
    """Write ``traj`` to ``path`` as CSV v1, atomically."""
    write_text_atomic(path, format_csv(traj))

