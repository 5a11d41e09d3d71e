"""Fetch Bitcraze's own cflib examples, unmodified, for the tests that run them (`make test` calls this).

The examples are not in cflib's wheel, and none of their code is kept in this repository: this
downloads the source distribution of the cflib that is installed (the same version, from the
package index pip is configured with) and extracts its ``examples/`` tree into DEST, with a
``VERSION`` file naming the release they came from. tests/test_cflib_examples.py runs them as a
lab user would, changing nothing but the URI (cflib's ``CFLIB_URI`` environment variable).

    python tools/cflib_examples.py DEST
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tarfile
import tempfile
from importlib.metadata import version
from pathlib import Path


def fetch(dest: Path) -> str:
    """Extract the installed cflib's examples into ``dest``; return the version. Up to date: nothing done."""
    ver = version("cflib")
    stamp = dest / "VERSION"
    if stamp.is_file() and stamp.read_text().strip() == ver:
        return ver
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--no-binary", ":all:",
                        f"cflib=={ver}", "-d", tmp], check=True)
        (sdist,) = Path(tmp).glob("cflib-*.tar.gz")
        top = f"cflib-{ver}/examples/"
        with tarfile.open(sdist) as tar:
            members = [m for m in tar.getmembers() if m.name.startswith(top) and (m.isfile() or m.isdir())]
            if not members:
                raise SystemExit(f"error: {sdist.name} has no examples/ directory")
            out = Path(tmp) / "out"
            tar.extractall(out, members=members, filter="data")
        if dest.exists():
            shutil.rmtree(dest)
        shutil.copytree(out / top, dest)
    stamp.write_text(ver + "\n")
    return ver


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: python tools/cflib_examples.py DEST")
    where = Path(sys.argv[1])
    print(f"cflib examples {fetch(where)} in {where}")
