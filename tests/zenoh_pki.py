"""A throw-away lab PKI for zenoh mutual-TLS tests, made with the openssl command line at test time.

One CA, then one EC P-256 certificate per common name, each with SAN localhost / 127.0.0.1 and
both server and client use (a zenoh peer listens and connects). No key ever leaves ``directory``.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from firmware_model.wire.zenoh_session import TlsFiles

_EXT = ("subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=critical,CA:FALSE\n"
        "keyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n")


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=30)


def make_pki(directory: Path, common_names: list[str], ca_name: str = "kickflight-lab-ca") -> dict[str, TlsFiles]:
    """Return TlsFiles per common name, all signed by one new CA written into ``directory``."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    _openssl("req", "-x509", *ec, "-keyout", f"{ca_name}.key", "-out", f"{ca_name}.pem", "-days", "2",
             "-subj", f"/CN={ca_name}", cwd=d)
    (d / "leaf.ext").write_text(_EXT)
    out = {}
    for cn in common_names:
        _openssl("req", *ec, "-keyout", f"{cn}.key", "-out", f"{cn}.csr", "-subj", f"/CN={cn}", cwd=d)
        _openssl("x509", "-req", "-in", f"{cn}.csr", "-CA", f"{ca_name}.pem", "-CAkey", f"{ca_name}.key",
                 "-CAcreateserial", "-out", f"{cn}.pem", "-days", "2", "-extfile", "leaf.ext", cwd=d)
        out[cn] = TlsFiles(ca=str(d / f"{ca_name}.pem"), cert=str(d / f"{cn}.pem"), key=str(d / f"{cn}.key"))
    return out
