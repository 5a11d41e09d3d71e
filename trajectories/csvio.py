"""The kickflight trajectory CSV formats v1 (planar) and v2 (3D) (``docs/CONTRACT.md``): strict reader, atomic writer.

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
strictly increasing, within the physical bounds of `trajectories.bounds`
(samples 0.1 ms to 10 s apart, |x|, |z| <= 1 km).

v2 (a 3D trajectory: ``Trajectory.y`` set) is the same with the magic line
``# kickflight-trajectory v2`` and the header ``t,x,y,z`` (y lateral, m, under
the same bounds). The writer writes v1 for a planar trajectory (y None), so
every planar file stays byte-identical, and v2 only when there is a y.
Blank lines may only trail the file. Anything else is an
:class:`~trajectories.errors.InputError` whose message is ``FILE:LINE: what``.
"""

from __future__ import annotations

import io
import math
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from trajectories.bounds import MIN_DT_S, first_violation, sample_reason
from trajectories.errors import InputError
from trajectories.files import MAX_TRAJECTORY_BYTES, read_input_file
from trajectories.trajectory import Trajectory

MAGIC = "# kickflight-trajectory v1"
HEADER = ("t", "x", "z")
MAGIC_V2 = "# kickflight-trajectory v2"
HEADER_V2 = ("t", "x", "y", "z")
_HEADERS: dict[str, tuple[str, ...]] = {MAGIC: HEADER, MAGIC_V2: HEADER_V2}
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


def _head_lines(text: str) -> Iterator[tuple[int, str, int]]:
    """Yield (line number, line without its CR, offset just after it) for each line of ``text``."""
    pos, number = 0, 1
    while pos <= len(text):
        end = text.find("\n", pos)
        stop = len(text) if end < 0 else end
        line = text[pos:stop]
        yield number, (line[:-1] if line.endswith("\r") else line), stop + 1
        if end < 0:
            return
        pos, number = end + 1, number + 1


def parse_csv_text(text: str, path: str) -> Trajectory:
    """Return the Trajectory in CSV v1 or v2 ``text``; ``path`` names it in error messages.

    Raises
    ------
    InputError
        ``path:LINE: what`` for every departure from the format, and for
        samples outside the physical bounds of `trajectories.bounds`.
    """
    text = text.rstrip()  # trailing blank lines (and the final newline) are fine
    if not text:
        raise _fail(path, 1, "empty file; expected the line '# kickflight-trajectory v1'")
    meta: dict[str, str] = {}
    meta_lines: dict[str, int] = {}
    header_line = data_at = 0
    columns: tuple[str, ...] = HEADER
    for number, line, after in _head_lines(text):
        if number == 1:
            if line.strip() not in _HEADERS:
                raise _fail(path, 1, f"expected '{MAGIC}' as the first line (or '{MAGIC_V2}'), got "
                                     f"{line.strip()[:40]!r}")
            columns = _HEADERS[line.strip()]
            continue
        if line.lstrip().startswith("#"):
            key, sep, value = line.lstrip()[1:].strip().partition(":")
            key = key.strip()
            if sep and _KEY.match(key):
                if key in meta:
                    raise _fail(path, number, f"metadata key {key!r} given twice")
                meta[key] = value.strip()
                meta_lines[key] = number
            continue
        if tuple(c.strip() for c in line.split(",")) != columns:
            raise _fail(path, number, f"header must be '{','.join(columns)}', got {line.strip()[:60]!r}")
        header_line, data_at = number, after
        break
    else:
        raise _fail(path, number, f"no header line '{','.join(columns)}' after the comment lines")
    data = text[data_at:] if data_at <= len(text) else ""
    if not data:
        raise _fail(path, header_line, "no data rows after the header; need at least 2")
    cols = _rows(data, path, header_line, columns)
    t, x, z = cols["t"], cols["x"], cols["z"]

    if "fps" in meta:
        try:
            fps = float(meta["fps"])
        except ValueError:
            fps = float("nan")
        if not (math.isfinite(fps) and 0 < fps <= 1.0 / MIN_DT_S):
            raise _fail(path, meta_lines["fps"],
                        f"fps: {meta['fps']!r} is not a positive number up to {1.0 / MIN_DT_S:g}")
    else:  # a hand-written file: the median frame interval is the honest guess
        fps = float(1.0 / np.median(np.diff(t)))
    traj_id = meta.get("id") or Path(path).stem
    source = meta.get("source") or "file"
    extra = {k: v for k, v in meta.items() if k not in _RESERVED}
    return Trajectory(t=t, x=x, z=z, fps=fps, id=traj_id, source=source, metadata=extra, y=cols.get("y"))


_NUMERIC_BYTES = b"0123456789.,+-eE \t\r\n"
_BLANK_LINE = re.compile(r"\n[ \t\r]*\n")  # inside the rows (the text is stripped at its end)
_BLANK_FIRST = re.compile(r"[ \t\r]*(?:\n|$)")


def _rows(data: str, path: str, header_line: int, columns: tuple[str, ...] = HEADER) -> dict[str, np.ndarray]:
    """Return the columns (t, x, z, and y in v2) of the data rows (the text after the header line), by name.

    The fast path hands text made only of digits, signs, points, exponents,
    commas and blanks, without blank lines, to numpy's C parser (a 64 MiB
    file in about a second); anything it does not take cleanly, or whose
    values break a rule, goes to the per-line reader, which names the line.
    """
    plain = data.isascii() and not data.encode("ascii").translate(None, _NUMERIC_BYTES)
    if plain and not _BLANK_FIRST.match(data) and not _BLANK_LINE.search(data):
        try:
            table = np.loadtxt(io.StringIO(data), delimiter=",", ndmin=2, dtype=np.float64, comments=None)
        except ValueError:
            table = None
        if table is not None and table.shape[1] == len(columns):
            c = {name: np.ascontiguousarray(table[:, i]) for i, name in enumerate(columns)}
            ok = np.asarray(np.isfinite(table).all(axis=1))
            ok[1:] &= np.diff(c["t"]) > 0
            if ok.all() and c["t"].shape[0] >= 2 and first_violation(c["t"], c["x"], c["z"], c.get("y")) is None:
                return c
    return _rows_per_line(data.split("\n"), path, header_line, columns)


def _rows_per_line(rows: list[str], path: str, header_line: int,
                   columns: tuple[str, ...] = HEADER) -> dict[str, np.ndarray]:
    """Return the columns read line by line, by name; InputError naming the first bad line."""
    n = len(rows)
    cols = {name: np.empty(n) for name in columns}
    t, x, z = cols["t"], cols["x"], cols["z"]
    y = cols.get("y")
    width = len(columns)
    names = ",".join(columns)
    for k, row in enumerate(rows):
        line = header_line + 1 + k
        row = row[:-1] if row.endswith("\r") else row
        if row.strip() == "":
            raise _fail(path, line, "empty line inside the data rows")
        if row.lstrip().startswith("#"):
            raise _fail(path, line, f"comment line after the header; metadata goes before '{names}'")
        cells = row.split(",")
        if len(cells) != width:
            raise _fail(path, line, f"expected {width} columns ({names}), got {len(cells)}")
        for name, cell in zip(columns, cells, strict=True):
            cols[name][k] = _number(cell, name, path, line)
        if k and t[k] <= t[k - 1]:
            raise _fail(path, line,
                        f"t={cells[0].strip()} is not after the previous t={rows[k - 1].split(',')[0].strip()}; t must "
                        "strictly increase")
        reason = sample_reason(float(t[k]), float(x[k]), float(z[k]), float(t[k - 1]) if k else None,
                               None if y is None else float(y[k]))
        if reason:
            raise _fail(path, line, reason)
    if n < 2:
        raise _fail(path, header_line + 1, "only 1 data row; need at least 2")
    return cols


def read_csv(path: str | os.PathLike[str]) -> Trajectory:
    """Return the Trajectory stored in the CSV v1 or v2 file at ``path``.

    Raises
    ------
    InputError
        The file is missing, unreadable or malformed (message ``FILE:LINE: what``).
    """
    name = str(path)
    data = read_input_file(name, "trajectory CSV", MAX_TRAJECTORY_BYTES)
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
    """Return ``traj`` as CSV text: v1 for a planar trajectory, v2 with a y (positions in 6 decimals, t in >= 6)."""
    if traj.n < 2:
        raise InputError(f"{traj.id}: a trajectory needs at least 2 samples")
    if not (np.all(np.isfinite(traj.t)) and np.all(np.isfinite(traj.x)) and np.all(np.isfinite(traj.z))
            and np.all(np.isfinite(traj.lateral))):
        raise InputError(f"{traj.id}: non-finite sample; refusing to write")
    if np.any(np.diff(traj.t) <= 0):
        raise InputError(f"{traj.id}: t must strictly increase")
    bad = first_violation(traj.t, traj.x, traj.z, traj.y)
    if bad is not None:  # the writer refuses what the reader would
        raise InputError(f"{traj.id}: sample {bad[0]}: {bad[1]}; refusing to write")
    head = [MAGIC if traj.y is None else MAGIC_V2, f"# id: {_clean_value('id', traj.id)}",
            f"# fps: {_format_fps(traj.fps)}", f"# source: {_clean_value('source', traj.source)}"]
    for key, value in traj.metadata.items():
        if not _KEY.match(key) or key in _RESERVED:
            raise InputError(f"metadata key {key!r}: must be letters, digits, '_', '.', '-' and not id/fps/source")
        head.append(f"# {key}: {_clean_value(key, value)}")
    head.append(",".join(HEADER if traj.y is None else HEADER_V2))
    td = _time_decimals(traj.t)
    tf = f"{{:.{td}f}}".format
    if traj.y is None:
        body = [f"{tf(a)},{_pos(b)},{_pos(c)}"
                for a, b, c in zip(traj.t.tolist(), traj.x.tolist(), traj.z.tolist(), strict=True)]
    else:
        body = [f"{tf(a)},{_pos(b)},{_pos(d)},{_pos(c)}"
                for a, b, d, c in zip(traj.t.tolist(), traj.x.tolist(), traj.y.tolist(), traj.z.tolist(), strict=True)]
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
    """Write ``traj`` to ``path`` as CSV v1 (planar) or v2 (with y), atomically."""
    write_text_atomic(path, format_csv(traj))

