"""The param port's misc requests cfclient and cflib make (default value, persistent store/get-state/clear)
answered as the firmware answers them, through unmodified cflib over the emulator's UDP CRTP link."""

from __future__ import annotations

import errno
import struct
import threading

import pytest
from crtp_support import connect, crtp_server

pytestmark = pytest.mark.integration

ANSWER_S = 3.0  # cflib resends an unanswered request every 0.2 s: no answer in 3 s is no answer


def _uri(instance: int) -> str:
    return f"udp://127.0.0.1:{19850 + instance}"


def _ask(call, name: str):
    """Call cflib's ``call(name, callback)``; return what the callback got, failing (not hanging) on silence."""
    got: list = []
    done = threading.Event()

    def callback(complete_name, value):
        got.append((complete_name, value))
        done.set()

    call(name, callback)
    assert done.wait(ANSWER_S), f"no answer to {call.__name__}({name})"
    assert got[0][0] == name
    return got[0][1]


def _set(param, name: str, value: float) -> float:
    """Set ``name`` with cflib and return the value the vehicle echoes back, failing (not hanging) on silence."""
    got: list[str] = []
    done = threading.Event()

    def updated(complete_name, value):
        got.append(value)
        done.set()

    group, short = name.split(".")
    param.add_update_callback(group=group, name=short, cb=updated)
    try:
        param.set_value(name, value)
        assert done.wait(ANSWER_S), f"no answer to set_value({name})"
    finally:
        param.remove_update_callback(group=group, name=short, cb=updated)
    return float(got[0])


def test_cfclient_selects_sets_stores_and_clears_a_gain(instance, tmp_path):
    with crtp_server(instance):
        scf = connect(_uri(instance), str(tmp_path))
        try:
            scf.wait_for_params()
            p = scf.cf.param
            toc = p.toc
            assert toc.get_element_by_complete_name("posCtlPid.xKp").is_persistent()
            assert not toc.get_element_by_complete_name("ctrlLee.Kpos_Px").is_persistent()
            # what cfclient asks when a parameter is selected, before it lets one set it
            assert _ask(p.get_default_value, "posCtlPid.xKp") == pytest.approx(2.0)
            assert _ask(p.get_default_value, "posCtlPid.thrustBase") == int(p.get_value("posCtlPid.thrustBase"))
            state = _ask(p.persistent_get_state, "posCtlPid.xKp")
            assert (state.is_stored, state.stored_value) == (False, None)
            assert state.default_value == pytest.approx(2.0)
            assert _set(p, "posCtlPid.xKp", 2.5) == pytest.approx(2.5)
            assert _ask(p.get_default_value, "posCtlPid.xKp") == pytest.approx(2.0)  # the start-up value stays
            assert _ask(p.persistent_store, "posCtlPid.xKp") is True
            state = _ask(p.persistent_get_state, "posCtlPid.xKp")
            assert state.is_stored and state.default_value == pytest.approx(2.0)
            assert state.stored_value == pytest.approx(2.5)
        finally:
            scf.close_link()
        scf = connect(_uri(instance), str(tmp_path))
        try:
            scf.wait_for_params()
            p = scf.cf.param
            assert float(p.get_value("posCtlPid.xKp")) == pytest.approx(2.5)
            assert _ask(p.persistent_get_state, "posCtlPid.xKp").is_stored  # the emulator's memory, this process
            assert _ask(p.persistent_clear, "posCtlPid.xKp") is True
            state = _ask(p.persistent_get_state, "posCtlPid.xKp")
            assert (state.is_stored, state.stored_value) == (False, None)
            assert _ask(p.persistent_clear, "posCtlPid.xKp") is False  # nothing stored: ENOENT, as kveDelete
            assert _set(p, "posCtlPid.xKp", 3.0) == pytest.approx(3.0)  # the queue behind the misc requests moves
        finally:
            scf.close_link()


def _raw(cf, port: int, channel: int, data: bytes, match: bytes) -> bytes:
    """Send one packet with cflib and return the data of the first answer starting with ``match``."""
    from cflib.crtp.crtpstack import CRTPPacket

    got: list[bytes] = []
    done = threading.Event()

    def cb(pk):
        if pk.channel == channel and bytes(pk.data[:len(match)]) == match and not done.is_set():
            got.append(bytes(pk.data))
            done.set()

    cf.add_port_callback(port, cb)
    try:
        pk = CRTPPacket()
        pk.set_header(port, channel)
        pk.data = data
        cf.send_packet(pk)
        assert done.wait(ANSWER_S), f"no answer to port {port} channel {channel} {data.hex()}"
    finally:
        cf.remove_port_callback(port, cb)
    return got[0]


def test_what_the_firmware_refuses_is_answered_with_its_error(instance, tmp_path):
    from cflib.crtp.crtpstack import CRTPPort

    with crtp_server(instance):
        scf = connect(_uri(instance), str(tmp_path))
        try:
            scf.wait_for_params()
            cf = scf.cf
            assert _ask(cf.param.get_default_value, "firmware.revision0") is None  # read-only: no default, ENOENT
            unknown = struct.pack("<H", 0xFFFF)
            for cmd in (3, 4, 5, 6, 7, 8):  # store, get state, clear, default v1, extended type v2, default v2
                req = bytes((cmd,)) + unknown
                assert _raw(cf, CRTPPort.PARAM, 3, req, req) == req + bytes((errno.ENOENT,))
            assert _raw(cf, CRTPPort.PARAM, 0, b"\x01", b"\x01")[:2] == b"\x01\x00"  # TOC v1: not supported, 0 items
            assert _raw(cf, CRTPPort.PARAM, 0, b"\x00\x00", b"\x00") == b"\x00"
            # the log port: a v1 create block (gone from the firmware) and a start of a block that does not exist
            assert _raw(cf, CRTPPort.LOGGING, 1, b"\x00\x07", b"\x00\x07") == bytes((0, 7, errno.ENOEXEC))
            assert _raw(cf, CRTPPort.LOGGING, 1, b"\x08\x09\x64\x00", b"\x08\x09") == bytes((8, 9, errno.ENOENT))
            assert _set(cf.param, "posCtlPid.zKp", 2.25) == pytest.approx(2.25)  # nothing left waiting in cflib
        finally:
            scf.close_link()
