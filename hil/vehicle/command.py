"""A MAVLink command awaiting its COMMAND_ACK, retried as MAVSDK retries (0.5 s timeout, 3 tries, confirmation++).

Polling instead of blocking lets the session keep streaming setpoints while a
mode change is in flight (PX4 leaves OFFBOARD when the stream pauses).
"""

from __future__ import annotations

import time
from typing import Protocol

from firmware_model.wire.mavlink import MAV_RESULT_IN_PROGRESS
from trajectories.errors import FlightAborted


class CommandLink(Protocol):
    """What a pending command needs of the link (``hil.vehicle.client.MavlinkClient``)."""

    def send_command_long(self, command: int, confirmation: int, params: tuple[float, ...]) -> None: ...

    def take_ack(self, command: int, since: float) -> int | None: ...


class PendingCommand:
    """A COMMAND_LONG awaiting its COMMAND_ACK; ``poll()`` resends on timeout, MAVSDK-style."""

    def __init__(self, link: CommandLink, command: int, params: tuple[float, ...], name: str,
                 timeout_s: float, tries: int, url: str) -> None:
        self.link = link
        self.url = url
        self.command = command
        self.params = params
        self.name = name
        self.timeout_s = timeout_s
        self.tries = tries
        self.attempt = 0
        self.first_sent = 0.0
        self.sent_at = 0.0
        self.deadline = 0.0

    def send(self) -> None:
        """Send (or resend, with the next ``confirmation`` number) the command."""
        self.sent_at = time.monotonic()
        if self.attempt == 0:
            self.first_sent = self.sent_at
        self.deadline = self.sent_at + self.timeout_s
        self.link.send_command_long(self.command, self.attempt, self.params)
        self.attempt += 1

    def poll(self) -> int | None:
        """Return the MAV_RESULT once acknowledged, None while waiting; FlightAborted when all tries time out."""
        result = self.link.take_ack(self.command, self.first_sent)
        if result == MAV_RESULT_IN_PROGRESS:  # the vehicle is on it: wait another timeout for the final answer
            self.deadline = time.monotonic() + self.timeout_s
            result = None
        if result is not None:
            return result
        if time.monotonic() < self.deadline:
            return None
        if self.attempt >= self.tries:
            raise FlightAborted(f"--vehicle {self.url}: {self.name}: no COMMAND_ACK after {self.tries} tries "
                                f"of {self.timeout_s:g} s")
        self.send()
        return None
