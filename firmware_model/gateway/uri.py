"""cflib URIs as `hil gateway --crazyflie` accepts them (cflib/crtp: radiodriver, usbdriver, udpdriver)."""

from __future__ import annotations

import re

from trajectories.errors import InputError

_FORMS = (
    re.compile(r"^radio://\d+/\d{1,3}(/(250K|1M|2M)(/[0-9A-Fa-f]{10})?)?(\?.*)?$"),  # radio://DEV/CHANNEL/RATE/ADDRESS
    re.compile(r"^usb://\d+$"),
    re.compile(r"^udp://[A-Za-z0-9.\-]+:\d{1,5}$"),
)


def check_uri(uri: str, where: str = "--crazyflie") -> str:
    """Return ``uri`` if it is a cflib radio://, usb:// or udp:// URI; InputError (exit 2) naming ``where``
    otherwise."""
    if any(f.match(uri) for f in _FORMS):
        if uri.startswith("radio://") and not 0 <= int(uri.split("/")[3]) <= 125:
            raise InputError(f"{where} {uri!r}: radio channel must be 0..125")
        if uri.startswith("udp://") and not 0 < int(uri.rsplit(":", 1)[1]) < 65536:
            raise InputError(f"{where} {uri!r}: UDP port must be 1..65535")
        return uri
    raise InputError(f"{where} {uri!r}: expected a cflib URI: radio://0/80/2M/E7E7E7E7E7, usb://0 or udp://HOST:PORT")
