"""The SimApp codec and the channel map against OpenFresco's protocol facts (design §11.1–11.2).

Reference values are OpenFresco's own: the ``OF_RemoteTest_*`` constants of
``SRC/FrescoGlobals.h``, the 11-int32 ID message and the vector layout of
``OPF_startSimAppSiteServer``, ``OF_Network_dataSize`` = 256 and GenericClient's
``dataSize`` rule. Byte strings are checked with ``struct``, not with the codec.
"""

from __future__ import annotations

import math
import struct
import typing

import numpy as np
import pytest
from pydantic import ValidationError

from rtdst.config.schema import NetworkLabConfig, WireUnits
from rtdst.lab.network import channels
from rtdst.lab.network.channels import UNIT_FACTORS, ChannelMap
from rtdst.lab.network.simapp import (
    Action,
    Frame,
    ProtocolError,
    Sizes,
    decode_action,
    required_data_size,
)

FRESCO_GLOBALS = {"OPEN": 1, "SETUP": 2, "SET_TRIAL_RESPONSE": 3, "EXECUTE": 4,
                  "COMMIT_STATE": 5, "GET_DAQ_RESPONSE": 6, "GET_DISP": 7, "GET_VEL": 8,
                  "GET_ACCEL": 9, "GET_FORCE": 10, "GET_TIME": 11, "GET_INITIAL_STIFF": 12,
                  "GET_TANGENT_STIFF": 13, "GET_DAMP": 14, "GET_MASS": 15, "SHUTDOWN": 98,
                  "DIE": 99}


def test_actions_are_openfresco_s():
    assert {a.name: int(a) for a in Action} == FRESCO_GLOBALS


def test_id_message_is_eleven_little_endian_int32():
    sizes = Sizes((3, 3, 3, 0, 1), (0, 0, 0, 3, 0), 256)
    raw = sizes.encode()
    assert raw == struct.pack("<11i", 3, 3, 3, 0, 1, 0, 0, 0, 3, 0, 256)
    assert len(raw) == 44
    assert Sizes.decode(raw) == sizes


def test_data_size_rule_of_the_clients():
    # GenericClient: at least OF_Network_dataSize (256), the action + every ctrl entry, and
    # every daq entry
    assert required_data_size((4, 4, 4, 0, 1), (0, 0, 0, 4, 0)) == 256
    assert required_data_size((100, 100, 100, 0, 1), (0, 0, 0, 100, 0)) == 302
    assert required_data_size((1, 0, 0, 0, 0), (0, 0, 400, 0, 0), 1) == 400
    assert Sizes.of((100, 100, 100, 0, 1), (0,) * 5).data_size == 302
    with pytest.raises(ProtocolError, match="cannot hold"):
        Sizes((10, 0, 0, 0, 0), (0,) * 5, 10)  # 1 + 10 > 10


@pytest.mark.parametrize("raw, match", [
    (b"\0" * 40, "40 bytes, expected 44"),
    (struct.pack("<11i", -1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 256), "negative"),
    (struct.pack("<11i", 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1 << 24), "dataSize"),
])
def test_bad_id_messages_are_refused(raw, match):
    with pytest.raises(ProtocolError, match=match):
        Sizes.decode(raw)


def test_layout_ctrl_after_the_action_daq_from_zero():
    sizes = Sizes((2, 0, 3, 0, 1), (1, 2, 0, 4, 0), 16)
    assert sizes.ctrl_slices() == {"disp": slice(1, 3), "vel": slice(3, 3),
                                   "accel": slice(3, 6), "force": slice(6, 6),
                                   "time": slice(6, 7)}
    assert sizes.daq_slices()["disp"] == slice(0, 1)
    assert sizes.daq_slices()["force"] == slice(3, 7)
    frame = Frame(sizes)
    frame.set_action(Action.SET_TRIAL_RESPONSE)
    frame.ctrl["disp"][:] = (0.1, 0.2)
    frame.ctrl["accel"][:] = (1.0, 2.0, 3.0)
    frame.ctrl["time"][0] = 0.5
    assert len(frame.raw) == 8 * 16
    assert struct.unpack("<16d", bytes(frame.raw))[:7] == (3.0, 0.1, 0.2, 1.0, 2.0, 3.0, 0.5)
    assert frame.action() == 3


def test_frames_in_one_buffer_are_consecutive_messages():
    """Slots of one buffer (the client's one send per step, the server's inbox) are the
    messages back to back on the wire, written in place."""
    sizes = Sizes((1, 0, 1, 0, 0), (2, 0, 0, 0, 0), 4)
    buffer = bytearray(3 * sizes.nbytes)
    frames = [Frame(sizes, buffer, i * sizes.nbytes) for i in range(3)]
    for i, f in enumerate(frames):
        f.set_action((Action.COMMIT_STATE, Action.SET_TRIAL_RESPONSE,
                      Action.GET_DAQ_RESPONSE)[i])
        f.ctrl["accel"][0] = 10.0 + i
    assert struct.unpack("<12d", bytes(buffer)) == (5.0, 0.0, 10.0, 0.0, 3.0, 0.0, 11.0,
                                                    0.0, 6.0, 0.0, 12.0, 0.0)
    assert [f.action() for f in frames] == [5, 3, 6]
    assert frames[1].view.nbytes == sizes.nbytes
    with pytest.raises(ValueError, match="does not fit"):
        Frame(sizes, buffer, 2 * sizes.nbytes + 8)


@pytest.mark.parametrize("value, match", [(3.5, "garbled"), (math.nan, "garbled"),
                                          (math.inf, "garbled"), (42.0, "unknown action 42"),
                                          (0.0, "unknown action 0")])
def test_garbled_and_unknown_actions(value, match):
    with pytest.raises(ProtocolError, match=match):
        decode_action(value)
    assert decode_action(99.0) == Action.DIE and decode_action(98.0) == Action.SHUTDOWN


def test_mismatch_names_each_difference():
    a = Sizes.of((1, 1, 1, 0, 1), (5, 1, 5, 4, 0))
    b = Sizes.of((1, 1, 1, 0, 1), (5, 1, 4, 4, 0))
    assert b.mismatch(a) == "sizeDaq[accel] = 4 (expected 5)"
    assert a.mismatch(a) == ""


def test_default_channel_map_for_four_floors():
    cmap = ChannelMap.resolve(NetworkLabConfig(), 4)
    assert cmap.sizes.ctrl == (1, 1, 1, 0, 1)
    assert cmap.sizes.daq == (5, 1, 5, 4, 0)  # disp: floors + table; accel: floors + table
    assert cmap.sizes.data_size == 256
    assert cmap.carries_shear and not cmap.carries_rocking


def test_units_round_trip_between_both_ends():
    """Client fills ctrl in wire units, the server reads SI back; server fills daq, the
    client reads SI back (g, mm, kN on the wire)."""
    cfg = NetworkLabConfig(units=WireUnits(accel="g", disp="mm", vel="mm/s", force="kN"))
    cmap = ChannelMap.resolve(cfg, 2)
    frame = Frame(cmap.sizes)
    src = np.array([0.01, 0.2, 9.80665, 0.0, 1.5, 0.0])  # x, v, a, rocking, t, zero
    channels.fill_ctrl(frame.values, src, cmap.ctrl_code, cmap.ctrl_factor)
    assert frame.ctrl["accel"][0] == pytest.approx(1.0)  # 1 g on the wire
    assert frame.ctrl["disp"][0] == pytest.approx(10.0)  # 10 mm
    back = np.zeros(6)
    channels.read_ctrl(frame.values, cmap.ctrl_code, cmap.ctrl_factor, back)
    np.testing.assert_allclose(back[[0, 1, 2, 4]], src[[0, 1, 2, 4]], rtol=1e-15)
    ext = np.arange(1.0, cmap.ext_size + 1)
    channels.fill_daq(frame.values, ext, cmap.daq_dest, cmap.daq_factor)
    got = np.zeros(cmap.ext_size)
    channels.read_daq(frame.values, cmap.daq_dest, cmap.daq_factor, got)
    kept = np.unique(cmap.daq_dest[cmap.daq_dest >= 0])
    np.testing.assert_allclose(got[kept], ext[kept], rtol=1e-15)
    shear = frame.daq["force"]
    np.testing.assert_allclose(shear, ext[2 * 2 + 3:3 * 2 + 3] / 1e3)  # N → kN


def test_unit_names_of_the_schema_have_factors():
    for kind, field in WireUnits.model_fields.items():
        assert set(typing.get_args(field.annotation)) == set(UNIT_FACTORS[kind])


@pytest.mark.parametrize("change, match", [
    ({"ctrl": {"accel": ["table_acceleration", "nonsense"]}}, "unknown channel 'nonsense'"),
    ({"daq": {"disp": ["floor_acceleration"]}}, "belongs in the accel vector, not disp"),
    ({"ctrl": {"accel": []}}, "must carry 'table_acceleration'"),
    ({"url": "http://lab:80"}, "url"),
])
def test_bad_channel_maps_are_refused_naming_the_entry(change, match):
    with pytest.raises(ValidationError, match=match):
        NetworkLabConfig(**change)
