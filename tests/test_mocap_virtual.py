"""The emulator's virtual mocap: rate, noise, latency and dropouts of what it puts on zenoh; payload parsing."""

import math
import statistics
import time

import pytest

from firmware_model.crazyflie.virtual_mocap import VirtualMocap
from firmware_model.wire.ports import ports
from firmware_model.wire.pose import MalformedPose, encode_pose, parse_pose
from firmware_model.wire.zenoh_session import loopback_config_text, open_session
from trajectories.errors import InputError


class Received:
    """Subscriber peer connected to the virtual mocap's listening session."""

    def __init__(self, port, body):
        self.samples = []  # (arrival sim time as seen by the test, parsed sample)
        self.now = 0.0
        self.session = open_session(connect=[f"tcp/127.0.0.1:{port}"], scouting=False)
        self.sub = self.session.declare_subscriber(f"mocap/{body}/pose", self._on)

    def _on(self, sample):
        self.samples.append((self.now, parse_pose(sample.payload.to_bytes())))

    def close(self):
        self.sub.undeclare()
        self.session.close()


def fly(vm, rx, seconds, pos=lambda t: (0.5, -0.25, 1.0), quat=(1.0, 0.0, 0.0, 0.0)):
    """Drive maybe_publish like the emulator: every 1 ms physics tick of sim time.

    A tick that published waits (up to 1 s of wall time) for zenoh to deliver what it published before the
    next tick, so a sample's arrival time is the tick that released it, not how far this loop ran on while
    the receiving thread waited for a core (that read 0.15 s for a 0.03 s latency on a loaded machine).
    """
    expected = len(rx.samples)
    for k in range(int(seconds * 1000)):
        t = k / 1000.0
        rx.now = t
        expected += vm.maybe_publish(t, pos(t), quat)
        deadline = time.monotonic() + 1.0
        while len(rx.samples) < expected and time.monotonic() < deadline:
            time.sleep(0.0002)
    time.sleep(0.2)


@pytest.fixture
def connected(tmp_path, instance):
    made = []
    port = ports(instance).fabric_host

    def make(**kw):
        cfg = tmp_path / f"vm{port}.json5"
        cfg.write_text(loopback_config_text(listen=[f"tcp/127.0.0.1:{port}"]))
        vm = VirtualMocap("cf9", str(cfg), **kw)
        rx = Received(port, "cf9")
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:  # wait for the route: a throwaway put that arrives
            vm._publisher.put(encode_pose(-1.0, (0, 0, 0), (1, 0, 0, 0)))
            time.sleep(0.02)
            if rx.samples:
                break
        rx.samples.clear()
        made.append((vm, rx))
        return vm, rx

    yield make
    for vm, rx in made:
        rx.close()
        vm.close()


@pytest.mark.integration
def test_publishes_the_true_pose_at_its_rate_with_the_configured_noise(connected):
    vm, rx = connected(rate_hz=120.0, noise_m=0.002)
    fly(vm, rx, 2.0)
    ts = [s.t for _, s in rx.samples]
    assert 238 <= len(ts) <= 241  # 2 s at 120 Hz
    gaps = [b - a for a, b in zip(ts, ts[1:])]
    assert max(gaps) < 0.0091 and min(gaps) > 0.0079  # 1 ms ticks on an 8.33 ms grid
    xs = [s.pos[0] for _, s in rx.samples]
    assert statistics.fmean(xs) == pytest.approx(0.5, abs=0.0005)
    assert statistics.pstdev(xs) == pytest.approx(0.002, rel=0.2)
    assert rx.samples[0][1].quat == (1.0, 0.0, 0.0, 0.0)


@pytest.mark.integration
def test_latency_delays_publication_in_sim_time(connected):
    vm, rx = connected(rate_hz=100.0, noise_m=0.0, latency_s=0.03)
    fly(vm, rx, 1.0)
    assert len(rx.samples) >= 95
    delays = [arrived - s.t for arrived, s in rx.samples]
    assert min(delays) >= 0.03 - 1e-9
    assert max(delays) < 0.03 + 0.06  # one physics tick plus the delivery sleeps of the test driver


@pytest.mark.unit
def test_next_due_t_names_the_next_frame_or_delayed_release():
    session = open_session(scouting=False)  # a real, unconnected peer: only the schedule is under test
    vm = VirtualMocap("cf1", None, rate_hz=100.0, noise_m=0.0, latency_s=0.003, session=session)
    try:
        assert vm.next_due_t == -math.inf  # nothing yet: the first call samples
        vm.maybe_publish(0.0, (0, 0, 1), (1, 0, 0, 0))
        assert vm.next_due_t == pytest.approx(0.003)  # the delayed sample's release comes before the next frame
        assert vm.maybe_publish(0.003, (0, 0, 1), (1, 0, 0, 0)) == 1
        assert vm.next_due_t == pytest.approx(0.01)
    finally:
        vm.close()
        session.close()


@pytest.mark.integration
def test_dropout_windows_publish_nothing(connected):
    vm, rx = connected(rate_hz=120.0, noise_m=0.0, dropouts=[(0.5, 0.8)])
    fly(vm, rx, 1.2)
    ts = [s.t for _, s in rx.samples]
    assert not [t for t in ts if 0.5 <= t < 0.8]
    assert [t for t in ts if t < 0.5] and [t for t in ts if t >= 0.8]
    assert vm.dropped == pytest.approx(0.3 * 120, abs=1)


@pytest.mark.integration
def test_maybe_publish_is_cheap_when_nothing_is_due(connected):
    vm, rx = connected(rate_hz=1.0, noise_m=0.0)
    vm.maybe_publish(0.0, (0, 0, 1), (1, 0, 0, 0))
    n = 100_000
    start = time.perf_counter()
    for k in range(n):
        vm.maybe_publish(0.5 * k / n, (0, 0, 1), (1, 0, 0, 0))
    per_call = (time.perf_counter() - start) / n
    assert vm.published == 1
    assert per_call < 20e-6  # generous on a shared 2-core machine; measured ~0.3 us


@pytest.mark.unit
@pytest.mark.parametrize("kw, field", [({"rate_hz": 0.0}, "rate_hz"), ({"noise_m": -1.0}, "noise_m"),
                                       ({"latency_s": math.nan}, "latency_s"), ({"dropouts": [(1.0, 0.5)]}, "dropouts")])
def test_bad_settings_are_refused_naming_the_field(kw, field):
    with pytest.raises(InputError, match=field):
        VirtualMocap("cf1", None, **kw)


@pytest.mark.unit
def test_a_missing_zenoh_config_is_an_input_error_naming_the_file(tmp_path):
    with pytest.raises(InputError, match="nope.json5"):
        VirtualMocap("cf1", str(tmp_path / "nope.json5"))


@pytest.mark.unit
@pytest.mark.parametrize("payload", [
    b"", b"{", b"null", b"[]", b'{"t": "0", "pos": [0, 0, 0], "quat": [1, 0, 0, 0]}',
    b'{"t": 0, "pos": [0, 0], "quat": [1, 0, 0, 0]}', b'{"t": 0, "pos": [0, 0, Infinity], "quat": [1, 0, 0, 0]}',
    b'{"t": 0, "pos": [0, 0, true], "quat": [1, 0, 0, 0]}', b'{"t": 0, "pos": [0, 0, 0], "quat": [2, 0, 0, 0]}',
    b'{"t": 0, "pos": [0, 0, 0]}', "{\"t\": 0, \"pos\": [0, 0, 0], \"quat\": [1, 0, 0, 0]}".encode("utf-16"),
])
def test_malformed_payloads_are_refused(payload):
    with pytest.raises(MalformedPose):
        parse_pose(payload)


@pytest.mark.unit
def test_the_encoder_and_parser_agree():
    s = parse_pose(encode_pose(1.25, (0.1, -0.2, 1.5), (0.9238795, 0.0, 0.0, 0.3826834)))
    assert s.t == 1.25 and s.pos == (0.1, -0.2, 1.5)
    assert s.quat == pytest.approx((0.9238795, 0.0, 0.0, 0.3826834), abs=1e-6)
