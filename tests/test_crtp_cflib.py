"""The emulated Crazyflie's CRTP face with unmodified cflib as the client: connect, TOCs, cache, params, log."""

from __future__ import annotations

import os
import time

import pytest
from crtp_support import connect, crtp_server

pytestmark = pytest.mark.integration


def _uri(instance: int) -> str:
    return f"udp://127.0.0.1:{19850 + instance}"


def test_connect_downloads_tocs_then_reconnects_from_the_cache(instance, tmp_path):
    with crtp_server(instance) as server:
        v = server.vehicle
        scf = connect(_uri(instance), str(tmp_path))
        try:
            scf.wait_for_params()
            cf = scf.cf
            assert cf.platform.get_protocol_version() == 12
            params = {f"{g}.{n}": e for g, names in cf.param.toc.toc.items() for n, e in names.items()}
            logs = {f"{g}.{n}": e for g, names in cf.log.toc.toc.items() for n, e in names.items()}
            assert len(params) == len(v.params.specs) and len(logs) == len(v.log.vars)
            for name in ("posCtlPid.xKp", "velCtlPid.vzKi", "pid_attitude.roll_kp", "pid_rate.yaw_kp", "ctrlMel.kp_xy",
                         "ctrlLee.Kpos_Px", "stabilizer.controller", "commander.enHighLevel"):
                assert name in params
            assert params["stabilizer.controller"].ctype == "uint8_t"
            assert params["posCtlPid.thrustBase"].ctype == "uint16_t"
            assert params["firmware.revision0"].get_readable_access() == "RO"
            assert params["posCtlPid.xKp"].get_readable_access() == "RW"
            for name in ("stateEstimate.x", "stateEstimate.vz", "stabilizer.yaw", "pm.vbat", "supervisor.info", "locSrv.x"):
                assert name in logs
            assert float(cf.param.get_value("posCtlPid.xKp")) == pytest.approx(2.0)
        finally:
            scf.close_link()
        served = v.params.toc.items_served + v.log.toc.items_served
        assert served == len(v.params.specs) + len(v.log.vars)
        assert any(f.endswith(".json") for f in os.listdir(tmp_path))  # cflib's cache, named by the CRCs
        scf = connect(_uri(instance), str(tmp_path))
        try:
            scf.wait_for_params()
            assert len(scf.cf.param.toc.toc) > 5
        finally:
            scf.close_link()
        assert v.params.toc.items_served + v.log.toc.items_served == served  # nothing asked again


def test_params_write_gains_and_switch_the_controller_in_flight(instance, tmp_path):
    with crtp_server(instance) as server:
        v = server.vehicle
        scf = connect(_uri(instance), str(tmp_path))
        try:
            scf.wait_for_params()
            p = scf.cf.param
            p.set_value("posCtlPid.zKp", 2.5)
            p.set_value("ctrlMel.kp_xy", 0.6)
            p.set_value("stabilizer.controller", 2)  # ControllerTypeMellinger
            deadline = time.monotonic() + 3.0
            while v.sim.controller != "mellinger" and time.monotonic() < deadline:
                time.sleep(0.02)
            assert v.sim.controller == "mellinger"
            assert v.sim.gains()["CF_MEL_KP_XY"] == pytest.approx(0.6)  # the stored gain went with the switch
            assert v.gain("pid", "CF_PID_Z_KP") == pytest.approx(2.5)
            p.set_value("stabilizer.controller", 3)  # INDI: not modelled, the controller stays
            time.sleep(0.3)
            assert v.sim.controller == "mellinger" and p.get_value("stabilizer.controller") == "2"
            p.set_value("stabilizer.controller", 5)
            time.sleep(0.3)
            assert v.sim.controller == "lee" and p.get_value("stabilizer.controller") == "5"
            with pytest.raises(AttributeError):
                p.set_value("firmware.revision0", 1)
        finally:
            scf.close_link()


def test_a_100_hz_log_block_arrives_every_10_ms(instance, tmp_path):
    from cflib.crazyflie.log import LogConfig

    with crtp_server(instance) as server:
        scf = connect(_uri(instance), str(tmp_path))
        try:
            stamps: list[int] = []
            conf = LogConfig("state", period_in_ms=10)
            for name in ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "pm.vbat", "supervisor.info"):
                conf.add_variable(name)
            conf.data_received_cb.add_callback(lambda ts, data, lc: stamps.append((ts, data)))
            scf.cf.log.add_config(conf)
            conf.start()
            time.sleep(1.0)
            conf.stop()
        finally:
            scf.close_link()
        assert server.vehicle.log.sent >= 90
    assert len(stamps) >= 85  # 1 s at 100 Hz, less the start-up of the block
    steps = {b[0] - a[0] for a, b in zip(stamps, stamps[1:])}
    assert steps == {10}  # firmware ms timestamps, one period apart
    data = stamps[-1][1]
    assert 3.0 < data["pm.vbat"] <= 4.2 and data["supervisor.info"] & 0x2  # armed (auto-arming)


def test_a_second_sender_neither_takes_the_link_nor_flies_the_vehicle(instance, tmp_path):
    # issue 21: log packets went to the latest sender, so one datagram every 5 ms from another local process
    # starved the gateway of its state and it landed; a radio address is one link
    import socket
    import struct

    from cflib.crazyflie.log import LogConfig

    with crtp_server(instance) as server:
        scf = connect(_uri(instance), str(tmp_path))
        intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            got: list[float] = []
            conf = LogConfig("z", period_in_ms=10)
            conf.add_variable("stateEstimate.z")
            conf.data_received_cb.add_callback(lambda ts, data, lc: got.append(time.monotonic()))
            scf.cf.log.add_config(conf)
            conf.start()
            time.sleep(0.5)
            quiet = time.monotonic()
            time.sleep(1.5)  # the link's own log rate on this machine now, before anyone else speaks
            intruder.connect(("127.0.0.1", 19850 + instance))
            intruder.setblocking(False)
            setpoint = bytes((0x70,)) + struct.pack("<Bffff", 7, 0.0, 0.0, 1.0, 0.0)  # port 7: position z = 1 m
            start, heard, sent = time.monotonic(), 0, 0
            while time.monotonic() - start < 2.0:
                intruder.send(setpoint)
                sent += 1
                try:
                    while intruder.recv(64):
                        heard += 1
                except (BlockingIOError, ConnectionRefusedError):
                    pass
                time.sleep(0.005)
            end = time.monotonic()
            before = sum(quiet <= t < start for t in got) / (start - quiet)  # log packets per second
            during = sum(start <= t < end for t in got) / (end - start)
        finally:
            intruder.close()
            scf.close_link()
        # the link keeps its log stream (the old face sent it to the latest sender: ~9 % of it reached the link);
        # rates, not counts, so a busy machine slows both windows alike
        assert during >= 0.6 * before, (during, before)
        assert heard == 0 and sent > 0 and server.refused > 0, (heard, sent, server.refused)
        assert not server.vehicle.sim.armed and server.vehicle.sim.state().pos[2] < 0.01


def test_a_client_that_reconnects_at_once_is_answered_at_once(instance):
    # the link's port closed (cflib closed it): the next client is the link at once, not LINK_QUIET_S later
    # (cflib sends its TOC requests once, so a connect whose first packets were ignored hung for good)
    import socket

    with crtp_server(instance):
        port = 19850 + instance
        for _ in range(2):  # the first client, then the one that replaces it
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.settimeout(0.3)
            try:
                s.sendto(b"\xff", ("127.0.0.1", port))  # the driver's null packet: answered by the link
                data, _ = s.recvfrom(64)
                assert data[:1] == b"\xff"
            finally:
                s.close()


def _probe(sock) -> int:
    """Send the driver's null packet on ``sock`` (connected, non-blocking); return the datagrams waiting for it."""
    sock.send(b"\xff")
    got = 0
    try:
        while sock.recv(64):
            got += 1
    except BlockingIOError:
        pass
    return got


def _write_answered(scf, acks: list, value: float, other, deadline_s: float = 3.0) -> tuple[float, int]:
    """Write posCtlPid.zKp = ``value`` from ``scf`` and wait for its answer, probing from ``other`` every 10 ms;
    return the monotonic time just before the write and what ``other`` was sent meanwhile."""
    said, heard = time.monotonic(), 0
    scf.cf.param.set_value("posCtlPid.zKp", value)
    while True:  # at least one probe per write, however fast the answer
        heard += _probe(other)
        time.sleep(0.01)
        if (acks and acks[-1][1] == pytest.approx(value)) or time.monotonic() - said > deadline_s:
            break
    assert acks and acks[-1][1] == pytest.approx(value), f"the link's write of {value} was not answered"
    return said, heard


@pytest.mark.timeout(20)
def test_a_link_that_goes_quiet_with_its_socket_open_passes_to_the_next_client_after_the_quiet_time(instance, tmp_path):
    # issue 21: "the first connected client until it goes quiet": client A (unmodified cflib) stops talking with its
    # socket open (a paused or hung gateway); no ICMP tells the face, only the silence: B is refused while A talks
    # and until LINK_QUIET_S after A's last datagram, then answered; A speaking again is refused while B holds it
    import socket

    from firmware_model.crtp.server import LINK_QUIET_S

    start = time.monotonic()
    with crtp_server(instance) as server:
        v = server.vehicle
        a = connect(_uri(instance), str(tmp_path))
        b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        b.connect(("127.0.0.1", 19850 + instance))
        b.setblocking(False)
        try:
            a.wait_for_params()
            acks: list[tuple[float, float]] = []
            a.cf.param.add_update_callback(group="posCtlPid", name="zKp",
                                           cb=lambda name, value: acks.append((time.monotonic(), float(value))))
            talk_from, heard, k = time.monotonic(), 0, 0
            while time.monotonic() - talk_from < 0.6:  # A talks: writes, each answered; B probing every 10 ms
                k += 1
                _, got = _write_answered(a, acks, 2.0 + 0.01 * (k % 50), b)
                heard += got
            a.cf.link_statistics.stop()  # joins the ping thread: nothing of A's but the last write follows
            said, got = _write_answered(a, acks, 3.0, b)
            talked_s, refused_talking = time.monotonic() - talk_from, server.refused
            assert heard + got == 0 and refused_talking > 20, (heard, got, refused_talking)
            assert v.gain("pid", "CF_PID_Z_KP") == pytest.approx(3.0)
            # A goes quiet, its socket open (cflib pings the link every 0.1 s: only a hung client is silent, so its
            # pinger is stopped with its last write); B keeps probing: refused until LINK_QUIET_S after A's last word
            last_refused = answered = None
            while answered is None and time.monotonic() - said < LINK_QUIET_S + 3.0:
                sent = time.monotonic()
                if _probe(b):
                    answered = time.monotonic()
                else:
                    last_refused = sent
                time.sleep(0.01)
            assert answered is not None, "B was never answered after A went quiet"
            assert last_refused is not None
            waited = answered - said  # said: just before A's last datagram left, so the face heard it later
            last_ack = acks[-1][0]  # after the face heard A's last datagram
            assert waited >= LINK_QUIET_S, f"B answered {waited:.3f} s after A's last word, before the quiet time"
            # refused well into the quiet time (a starved test thread may miss a probe or two: no tighter bound)
            assert last_refused - last_ack > LINK_QUIET_S / 2, "B was not refused into the quiet time"
            # B holds the link (probing every 10 ms); A speaks again: refused, its write neither answered nor made
            refused, b_heard, t0 = server.refused, 0, time.monotonic()
            a.cf.param.set_value("posCtlPid.zKp", 3.5)
            while time.monotonic() - t0 < 0.6:
                b_heard += _probe(b)
                time.sleep(0.01)
            assert b_heard > 0 and acks[-1][1] == pytest.approx(3.0), (b_heard, acks[-1])
            assert server.refused > refused and v.gain("pid", "CF_PID_Z_KP") == pytest.approx(3.0)
        finally:
            b.close()
            a.close_link()
    print(f"A talked {talked_s:.2f} s ({k + 1} writes), B refused {refused_talking} times; B answered "
          f"{waited:.3f} s after A's last word (quiet time {LINK_QUIET_S} s); test {time.monotonic() - start:.2f} s")
