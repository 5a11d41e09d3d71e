"""Open a zenoh session: the one place in the tree that turns ``--zenoh-config`` into a session.

Both ends of the mocap fabric use it: the emulated vehicle's virtual mocap
(``firmware_model.crazyflie.virtual_mocap``) and the bridge (``mocap_bridge``), and so
may the host. It lives in ``firmware_model`` because ``mocap_bridge`` and
``hil`` may import ``firmware_model`` but ``firmware_model`` imports neither
(tests/test_structure.py keeps that layering); it depends on nothing of ours but the error family.

Configuration is zenoh's own JSON5 file format (the one ``zenohd -c`` reads),
so a lab's router set-up is written once and shared by every process. Without
a file the session is a peer that listens on loopback only
(``tcp/127.0.0.1:0`` unless ``listen`` says otherwise) with multicast
scouting off: nothing the project opens by default is reachable from, or
announces itself to, the network. Every config the project writes
(`loopback_config_text`, `secure_config_text`) keeps to the same rule.

`secure_config_text` adds mutual TLS (every link ``tls/``, both sides show a
certificate signed by the lab's CA) and zenoh's access control keyed on the
certificates' common names: only the mocap publisher may put ``mocap/**``,
only the bridge ``kickflight/**`` (mocap_bridge/README.md, "Securing zenoh").
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Sequence, TypedDict

from trajectories.errors import InputError
from trajectories.files import read_input_file

LOOPBACK_LISTEN = "tcp/127.0.0.1:0"  # a loopback port of the OS's choosing: zenoh's own default is every interface
# Without a config file, the processes of instance N meet on loopback ports instead of scouting:
# the mocap publisher (the emulator's virtual mocap) listens on RENDEZVOUS_BASE + N, the bridge
# on RENDEZVOUS_BASE + 40 + N (connecting to the publisher), the host connects to both.
# N < 40 (hil instances), so 17400-17479 never meet `hil fly`'s own fabric (17500-17579).
RENDEZVOUS_BASE = 17400
ROLES = ("mocap", "bridge", "host")
MOCAP_PUBLISHER_CN = "kickflight-mocap"  # certificate common name of the process that may put mocap/**
BRIDGE_CN = "kickflight-bridge"  # ... that may put kickflight/**
ROUTER_CN = "kickflight-router"  # ... of a lab's zenoh router, which its clients trust to have checked the above


def _zenoh():
    # imported here: zenoh loads a native library, which `hil --help` must not pay for
    import zenoh

    return zenoh


def _message(exc: Exception) -> str:
    # zenoh appends the Rust source location ("at /root/.cargo/...lib.rs:1486."): useless to a user
    text = " ".join(str(exc).split())
    cut = text.find(" at /")
    return text[:cut] if cut > 0 else text


def make_config(
    config_path: str | None = None,
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    scouting: bool | None = None,
    mode: str | None = None,
):
    """Return a ``zenoh.Config`` from ``config_path`` (JSON5) or defaults, with overrides applied.

    Parameters
    ----------
    config_path : zenoh JSON5 configuration file, or None for a default peer.
    listen, connect : endpoints such as ``tcp/127.0.0.1:17400`` (added to the file's).
    scouting : False turns multicast scouting off (tests), None keeps the file's/default.
    mode : "peer" | "client" | "router"; None keeps the file's (default peer).

    Raises
    ------
    InputError naming the file (or the option) when zenoh rejects it.
    """
    zenoh = _zenoh()
    where = config_path or "--zenoh-config"
    if config_path is not None:
        if not os.path.exists(config_path):
            raise InputError(f"{config_path}: zenoh config file not found")
        text = read_input_file(config_path, "zenoh config").decode("utf-8", errors="replace")
        try:
            config = zenoh.Config.from_json5(text)
        except zenoh.ZError as exc:
            raise InputError(f"{config_path}: not a valid zenoh config: {_message(exc)}") from None
    else:
        config = zenoh.Config()
        if not listen:
            listen = (LOOPBACK_LISTEN,)
        if scouting is None:
            scouting = False
    try:
        if mode is not None:
            config.insert_json5("mode", json.dumps(mode))
        elif config_path is None:
            config.insert_json5("mode", '"peer"')
        if scouting is not None:
            config.insert_json5("scouting/multicast/enabled", json.dumps(bool(scouting)))
        if listen:
            config.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if connect:
            config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    except zenoh.ZError as exc:
        raise InputError(f"{where}: {_message(exc)}") from None
    return config


class Endpoints(TypedDict, total=False):
    """``open_session`` keywords: the zenoh endpoints to listen on and to connect to."""

    listen: list[str]
    connect: list[str]


def default_endpoints(role: str, instance: int) -> Endpoints:
    """Return ``listen``/``connect`` loopback endpoints of ``role`` for instance N (used without a config file)."""
    mocap = f"tcp/127.0.0.1:{RENDEZVOUS_BASE + instance}"
    bridge = f"tcp/127.0.0.1:{RENDEZVOUS_BASE + 40 + instance}"
    if role == "mocap":
        return {"listen": [mocap], "connect": []}
    if role == "bridge":
        return {"listen": [bridge], "connect": [mocap]}
    if role == "host":
        return {"listen": [LOOPBACK_LISTEN], "connect": [mocap, bridge]}
    raise ValueError(f"role {role!r}: one of {ROLES}")


def open_session(
    config_path: str | None = None,
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    scouting: bool | None = None,
    mode: str | None = None,
):
    """Return an open ``zenoh.Session`` (arguments as ``make_config``); the caller closes it.

    Raises
    ------
    InputError naming the file when the configuration is refused or an
    endpoint cannot be bound (e.g. a listen port already in use).
    """
    zenoh = _zenoh()
    config = make_config(config_path, listen=listen, connect=connect, scouting=scouting, mode=mode)
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise InputError(f"{config_path or '--zenoh-config'}: cannot open zenoh session: {_message(exc)}") from None


def loopback_config_text(*, listen: Sequence[str] = (), connect: Sequence[str] = ()) -> str:
    """Return a zenoh JSON5 config (peer, multicast scouting off, explicit endpoints) as text.

    What tests and ``hil fly`` write to a file and hand to child processes as
    ``--zenoh-config``, so that nothing scouts the network. Without ``listen``
    the peer listens on a loopback port (zenoh's default would be every interface).
    """
    return json.dumps(_peer_doc(listen, connect), indent=2) + "\n"


def _peer_doc(listen: Sequence[str], connect: Sequence[str]) -> dict:
    return {
        "mode": "peer",
        "scouting": {"multicast": {"enabled": False}},
        "listen": {"endpoints": list(listen) or [LOOPBACK_LISTEN]},
        "connect": {"endpoints": list(connect)},
    }


@dataclass(frozen=True)
class TlsFiles:
    """PEM files of one fabric member: the lab CA, and this member's certificate and key."""

    ca: str  # path, the CA certificate every member's certificate is signed by
    cert: str  # path, this member's certificate (its common name is its ACL identity)
    key: str  # path, this member's private key


def secure_config_text(tls: TlsFiles, *, listen: Sequence[str] = (), connect: Sequence[str] = (),
                       mocap_publishers: Sequence[str] = (MOCAP_PUBLISHER_CN,),
                       bridges: Sequence[str] = (BRIDGE_CN,), members: Sequence[str] = (), mode: str = "peer") -> str:
    """Return a zenoh JSON5 config with mutual TLS and access control (zenoh 1.x) as text.

    Endpoints are ``tls/HOST:PORT``. Every member trusts only certificates
    signed by ``tls.ca`` and shows ``tls.cert`` (``enable_mtls``). The access
    control (default deny) lets a member receive ``put`` on ``mocap/**`` only
    from a certificate whose common name is in ``mocap_publishers``, and on
    ``kickflight/**`` only from ``bridges``; ``members`` (with both lists) may
    declare subscribers and publishers anywhere and send what they publish.
    ``mode`` "router" makes this the lab's router (it enforces these rules on
    every client's link); its clients use `secure_router_client_text`.
    """
    doc = _peer_doc(listen or ["tls/127.0.0.1:0"], connect)
    doc["mode"] = mode
    doc["transport"] = {"link": {"tls": {
        "root_ca_certificate": tls.ca,
        "listen_certificate": tls.cert, "listen_private_key": tls.key,
        "connect_certificate": tls.cert, "connect_private_key": tls.key,
        "enable_mtls": True,
        "verify_name_on_connect": False,  # identities are the CNs below, not host names; the CA still vouches
    }}}
    everyone = sorted({*mocap_publishers, *bridges, *members})
    declares = ["declare_subscriber", "declare_queryable", "liveliness_token", "declare_liveliness_subscriber",
                "liveliness_query", "query", "reply"]
    doc["access_control"] = {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {"id": "declare", "messages": declares, "flows": ["ingress", "egress"], "permission": "allow",
             "key_exprs": ["**"]},
            {"id": "send", "messages": ["put", "delete"], "flows": ["egress"], "permission": "allow",
             "key_exprs": ["mocap/**", "kickflight/**"]},
            {"id": "mocap-in", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
             "key_exprs": ["mocap/**"]},
            {"id": "state-in", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
             "key_exprs": ["kickflight/**"]},
        ],
        "subjects": [
            {"id": "members", "cert_common_names": everyone},
            {"id": "mocap-publishers", "cert_common_names": list(mocap_publishers)},
            {"id": "bridges", "cert_common_names": list(bridges)},
        ],
        "policies": [
            {"rules": ["declare", "send"], "subjects": ["members"]},
            {"rules": ["mocap-in"], "subjects": ["mocap-publishers"]},
            {"rules": ["state-in"], "subjects": ["bridges"]},
        ],
    }
    return json.dumps(doc, indent=2) + "\n"


def secure_router_client_text(tls: TlsFiles, router: str, *, router_cn: str = ROUTER_CN) -> str:
    """Return the zenoh JSON5 config of a client of the lab's router at ``router`` (``tls/HOST:PORT``), as text.

    Mutual TLS as `secure_config_text`; every message now reaches this client
    through the router, so its own access control lets in what the router
    (certificate ``router_cn``) forwards, and nothing from anyone else: the
    router is where the common names are checked (its config is
    `secure_config_text` with ``mode="router"``).
    """
    return secure_config_text(tls, listen=["tls/127.0.0.1:0"], connect=[router], mocap_publishers=[router_cn],
                              bridges=[router_cn], members=[router_cn], mode="client")
