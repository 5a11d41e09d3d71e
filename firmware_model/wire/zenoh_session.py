"""Open a zenoh session: the one place in the tree that turns ``--zenoh-config`` into a session.

Both ends of the mocap fabric use it: the emulated vehicle's virtual mocap
(``firmware_model.crazyflie.virtual_mocap``) and the bridge (``mocap_bridge``), and so
may the host. It lives in ``firmware_model`` because ``mocap_bridge`` and
``hil`` may import ``firmware_model`` but ``firmware_model`` imports neither
(shared/DESIGN.md); it depends on nothing of ours but the error family.

Configuration is zenoh's own JSON5 file format (the one ``zenohd -c`` reads),
so a lab's router set-up is written once and shared by every process. Without
a file the session is a peer with zenoh's defaults (multicast scouting on, so
peers on one LAN find each other). Tests pass explicit ``listen``/``connect``
loopback endpoints with scouting off, which never touches the network.
"""

from __future__ import annotations

import json
import os
from typing import Sequence

from trajectories.errors import InputError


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
        if not os.path.isfile(config_path):
            raise InputError(f"{config_path}: zenoh config file not found")
        try:
            config = zenoh.Config.from_file(config_path)
        except zenoh.ZError as exc:
            raise InputError(f"{config_path}: not a valid zenoh config: {_message(exc)}") from None
    else:
        config = zenoh.Config()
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
    ``--zenoh-config``, so that nothing scouts the network.
    """
    doc = {
        "mode": "peer",
        "scouting": {"multicast": {"enabled": False}},
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": list(connect)},
    }
    return json.dumps(doc, indent=2) + "\n"
