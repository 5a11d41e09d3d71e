"""The local ports of instance N, as PX4 SITL numbers them: one table for the emulator, the host, the bridge and tests.

PX4 SITL instance N (``px4-rc.mavlink``): the API/offboard link sends to
UDP 14540+N from local port 14580+N; the GCS link sends to 14550 from
18570+N. The emulated Crazyflie's CRTP face listens on 19850+N, the port
CrazySim's software-in-the-loop Crazyflie and cflib's ``udp://`` driver use.
``hil fly --mocap zenoh`` lays its zenoh fabric out on
17500 + 2 N (host) and the next port (emulator). N is at most 39: from 40 on
PX4's numbering collides with itself (14540+40 is instance 0's 14580).
"""

from __future__ import annotations

from dataclasses import dataclass

API_TARGET_BASE = 14540  # PX4 SITL: API/offboard link remote port (MAVSDK udpin://0.0.0.0:14540), + instance
API_LOCAL_BASE = 14580  # PX4 SITL: API/offboard link local port (the vehicle side), + instance
GCS_TARGET_PORT = 14550  # PX4 SITL: ground station port (QGroundControl, MAVProxy), shared
GCS_LOCAL_BASE = 18570  # PX4 SITL: GCS link local port, + instance
CRTP_BASE = 19850  # CrazySim / cflib udp:// Crazyflie, + instance
FABRIC_BASE = 17500  # zenoh fabric of `hil fly --mocap zenoh`: two ports per instance
# PX4 SITL's own scheme collides from instance 40 on: its API target 14540+N is the API local port
# of instance N-40 (14580+M). Refused rather than renumbered, so ports stay PX4's.
MAX_INSTANCE = 39


@dataclass(frozen=True)
class Ports:
    """Every local port instance ``n`` uses (UDP unless named tcp)."""

    instance: int
    api_target: int  # the host's API port: the vehicle sends here
    api_local: int  # the vehicle's API port: the host and the bridge send here
    gcs_target: int  # the ground station port (shared by all instances)
    gcs_local: int  # the vehicle's GCS port
    crtp: int  # the emulated Crazyflie's CRTP port
    fabric_host: int  # tcp: the host's zenoh listen port
    fabric_emulator: int  # tcp: the emulator's zenoh listen port

    @property
    def host_url(self) -> str:
        """Return the pymavlink URL on which the host hears this instance (``udpin:0.0.0.0:14540+N``)."""
        return f"udpin:0.0.0.0:{self.api_target}"

    @property
    def vehicle_url(self) -> str:
        """Return the pymavlink URL a companion (the mocap bridge) sends to (``udpout:127.0.0.1:14580+N``)."""
        return f"udpout:127.0.0.1:{self.api_local}"

    @property
    def crtp_uri(self) -> str:
        """Return the cflib URI of the emulated Crazyflie (``udp://127.0.0.1:19850+N``)."""
        return f"udp://127.0.0.1:{self.crtp}"


def ports(instance: int) -> Ports:
    """Return the ports of ``instance`` (0..MAX_INSTANCE)."""
    if not 0 <= instance <= MAX_INSTANCE:
        raise ValueError(f"instance must be within 0..{MAX_INSTANCE}, got {instance}")
    fabric = FABRIC_BASE + 2 * instance
    return Ports(instance=instance, api_target=API_TARGET_BASE + instance, api_local=API_LOCAL_BASE + instance,
                 gcs_target=GCS_TARGET_PORT, gcs_local=GCS_LOCAL_BASE + instance, crtp=CRTP_BASE + instance,
                 fabric_host=fabric, fabric_emulator=fabric + 1)
