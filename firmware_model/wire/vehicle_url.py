"""What ``--vehicle`` names, parsed once into a typed ``VehicleTarget``; and pymavlink's serial device form.

    emulated              hil fly starts `hil emulate` (PX4-like, MAVLink) on instance N
    MAVLINK_URL           any MAVLink vehicle: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, serial:DEV[:BAUD]
    crazyflie:CFLIB_URI   a real Crazyflie through the gateway (radio://0/80/2M/E7E7E7E7E7, usb://0, udp://HOST:PORT)
    crazyflie:emulated    the emulated Crazyflie's CRTP face behind the gateway

The URL forms are pymavlink's, plus MAVSDK's ``serial:`` spelling. Parsing
refuses anything else with an ``InputError`` naming the option.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from trajectories.errors import InputError

MAVLINK_PREFIXES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:", "serial:", "/dev/", "COM")
CFLIB_PREFIXES = ("radio://", "usb://", "udp://", "debug://")
DEFAULT_BAUD = 921600  # bd: the Crazyflie/PX4 USB and telemetry-radio companion default


class VehicleKind(str, enum.Enum):
    """How the host reaches the vehicle."""

    EMULATED = "emulated"  # `hil emulate` child, MAVLink face
    MAVLINK = "mavlink"  # a MAVLink URL
    CRAZYFLIE = "crazyflie"  # a Crazyflie (cflib URI) behind the gateway
    CRAZYFLIE_EMULATED = "crazyflie-emulated"  # `hil emulate --face crtp` behind the gateway


@dataclass(frozen=True)
class VehicleTarget:
    """A parsed ``--vehicle``: its kind and, for URLs, the address."""

    kind: VehicleKind
    spec: str  # what the user wrote (for messages and metrics.json)
    url: str | None = None  # MAVLink URL (MAVLINK) or cflib URI (CRAZYFLIE); None for the emulated kinds

    @property
    def starts_children(self) -> bool:
        """True when `hil fly` starts (and stops) the vehicle side itself."""
        return self.kind is not VehicleKind.MAVLINK


def parse_vehicle(spec: str, where: str = "--vehicle") -> VehicleTarget:
    """Return the ``VehicleTarget`` of ``spec``; InputError naming ``where`` when it is none of the forms."""
    if spec == "emulated":
        return VehicleTarget(VehicleKind.EMULATED, spec)
    if spec.startswith("crazyflie:"):
        rest = spec[len("crazyflie:"):]
        if rest == "emulated":
            return VehicleTarget(VehicleKind.CRAZYFLIE_EMULATED, spec)
        if rest.startswith(CFLIB_PREFIXES) and len(rest) > rest.index("://") + 3:
            return VehicleTarget(VehicleKind.CRAZYFLIE, spec, rest)
        raise InputError(f"{where} {spec!r}: expected crazyflie:emulated or crazyflie:CFLIB_URI "
                         "(radio://0/80/2M/E7E7E7E7E7, usb://0, udp://HOST:PORT)")
    if spec.startswith(MAVLINK_PREFIXES):
        return VehicleTarget(VehicleKind.MAVLINK, spec, spec)
    raise InputError(f"{where} {spec!r}: expected 'emulated' or a MAVLink URL "
                     "(udpin:0.0.0.0:14540, udpout:HOST:PORT, tcp:HOST:PORT, serial:/dev/ttyACM0:921600)")


def split_serial(url: str) -> tuple[str, int | None]:
    """Return (device, baud or None) of ``serial:DEV[:BAUD]`` (MAVSDK's ``serial:///dev/...`` too); other URLs as they
    are.

    pymavlink takes a serial port as a bare path with a separate baud rate;
    the ``serial:`` form is MAVSDK's. The baud is None when the URL has none.
    """
    if not url.startswith("serial:"):
        return url, None
    rest = url[len("serial:"):]
    if rest.startswith("//"):  # MAVSDK's serial:///dev/ttyACM0:57600
        rest = rest[2:]
    dev, sep, baud = rest.rpartition(":")
    if sep and baud.isdigit():
        return dev, int(baud)
    return rest, None


def serial_device(url: str) -> tuple[str, int]:
    """Return (pymavlink device, baud) for a URL: ``serial:DEV[:BAUD]`` becomes DEV at BAUD (default 921600)."""
    dev, baud = split_serial(url)
    return dev, DEFAULT_BAUD if baud is None else baud
