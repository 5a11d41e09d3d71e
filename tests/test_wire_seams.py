"""The shared wire rules and the host's vehicle seam: ports, --vehicle parsing, the PX4 dialect, the frames helpers."""

import math

import pytest

from firmware_model.wire import frames, mavlink, px4
from firmware_model.wire.ports import ports
from firmware_model.wire.vehicle_url import VehicleKind, parse_vehicle, serial_device
from hil.vehicle.dialect import Px4Dialect, dialect_for
from hil.vehicle.interface import FlightMode, VehicleStatus
from trajectories.errors import InputError

pytestmark = pytest.mark.unit


def test_ports_of_an_instance_are_px4_sitl_s():
    p = ports(3)
    assert (p.api_target, p.api_local, p.gcs_target, p.gcs_local, p.crtp) == (14543, 14583, 14550, 18573, 19853)
    assert p.host_url == "udpin:0.0.0.0:14543" and p.vehicle_url == "udpout:127.0.0.1:14583"
    assert p.crtp_uri == "udp://127.0.0.1:19853"
    assert (p.fabric_host, p.fabric_emulator) == (17506, 17507)
    with pytest.raises(ValueError):
        ports(40)  # PX4 SITL's own scheme collides from 40: 14540+40 is instance 0's 14580


@pytest.mark.parametrize("spec, kind, url", [
    ("emulated", VehicleKind.EMULATED, None),
    ("udpin:0.0.0.0:14540", VehicleKind.MAVLINK, "udpin:0.0.0.0:14540"),
    ("serial:/dev/ttyACM0:921600", VehicleKind.MAVLINK, "serial:/dev/ttyACM0:921600"),
    ("crazyflie:radio://0/80/2M/E7E7E7E7E7", VehicleKind.CRAZYFLIE, "radio://0/80/2M/E7E7E7E7E7"),
    ("crazyflie:udp://127.0.0.1:19850", VehicleKind.CRAZYFLIE, "udp://127.0.0.1:19850"),
    ("crazyflie:emulated", VehicleKind.CRAZYFLIE_EMULATED, None),
])
def test_vehicle_specs_parse_into_typed_targets(spec, kind, url):
    t = parse_vehicle(spec)
    assert (t.kind, t.url, t.spec) == (kind, url, spec)
    assert t.starts_children == (kind is not VehicleKind.MAVLINK)


@pytest.mark.parametrize("spec", ["emulate", "http://x", "crazyflie:", "crazyflie:radio://", "crazyflie:foo"])
def test_bad_vehicle_specs_are_refused_naming_the_option(spec):
    with pytest.raises(InputError, match="--vehicle"):
        parse_vehicle(spec)


def test_serial_urls_split_device_and_baud():
    assert serial_device("serial:///dev/ttyUSB0:57600") == ("/dev/ttyUSB0", 57600)
    assert serial_device("serial:/dev/ttyACM0") == ("/dev/ttyACM0", 921600)
    assert serial_device("tcp:h:5760") == ("tcp:h:5760", 921600)


@pytest.mark.parametrize("mode", list(FlightMode))
def test_px4_dialect_round_trips_every_neutral_mode(mode):
    d = Px4Dialect()
    flag, main, sub = d.set_mode_params(mode)
    assert flag == mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert d.mode_of((int(main) << 16) | (int(sub) << 24)) is mode


def test_the_dialect_is_chosen_from_heartbeat_autopilot():
    assert isinstance(dialect_for(mavlink.MAV_AUTOPILOT_PX4), Px4Dialect)
    assert dialect_for(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA) is None  # docs/dialects.md sketches it


def test_px4_failsafe_reading_names_the_mode_the_vehicle_chose():
    d = Px4Dialect()
    land = px4.Px4Mode.LAND.custom_mode
    assert d.failsafe(VehicleStatus(mode=FlightMode.OFFBOARD), FlightMode.OFFBOARD) is None
    said = d.failsafe(VehicleStatus(mode=FlightMode.LAND, custom_mode=land), FlightMode.OFFBOARD)
    assert said == "the vehicle left OFFBOARD on its own (now LAND): its failsafe"


def test_euler_and_rotation_helpers_agree_with_the_quaternion():
    yaw = 0.7
    q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    assert frames.yaw_of_quat(*q) == pytest.approx(yaw)
    assert frames.euler_zyx(*q) == pytest.approx((0.0, 0.0, yaw))
    assert frames.quat_rotate(q, (1.0, 0.0, 0.0)) == pytest.approx((math.cos(yaw), math.sin(yaw), 0.0))
