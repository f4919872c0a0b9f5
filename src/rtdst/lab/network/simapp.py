"""OpenFresco's SimApp wire protocol: the ID message and the fixed-size vectors (design §11.1).

Facts (from OpenFresco ``SRC/FrescoGlobals.h``, ``SRC/interpreter/OpenFrescoCommands.cpp``
``OPF_startSimAppSiteServer``, ``SRC/simApplicationClient/c/genericClient.c`` and
``openSees/GenericClient.cpp``; OpenSees ``SRC/actor/channel/TCP_Socket.cpp``,
``UDP_Socket.cpp``):

- The client opens with one **ID message**: 11 int32 — ``sizeCtrl[5]``, ``sizeDaq[5]`` (each
  in the order disp, vel, accel, force, time) and ``dataSize``.
- Every later message either way is exactly ``dataSize`` float64. Client → server: entry 0 is
  the :class:`Action`; ``setTrialResponse`` and ``commitState`` carry the ctrl vectors from
  entry 1 on, in the order disp, vel, accel, force, time, each of its announced size (absent
  sizes take no room). Server → client (only for the ``get*`` actions 6–15): the daq vectors
  from entry 0 on, same order; a single ``getDisp``/``getForce``… fills only its own slot.
- ``dataSize ≥ max(1 + Σ sizeCtrl, Σ sizeDaq)`` (clients also make room for an ``n × n``
  matrix and start from ``OF_Network_dataSize`` = 256).
- No header, no length prefix, no byte-order negotiation (``checkEndianness`` is off in the
  site server): raw machine words. Every platform OpenFresco runs on is little-endian, so this
  codec writes little-endian explicitly (``<i4``, ``<f8``).
- UDP: the client sends one byte, the server answers one byte (both OpenFresco's
  ``udp_socket.c`` and OpenSees' ``UDP_Socket``; rtdst makes it optional both ways), then a
  message goes in datagrams of at most ``MAX_UDP_DATAGRAM`` bytes (9126 in the sources read;
  builds differ), read back in the same chunks; rtdst gathers any size (design §11.1).

Pure and allocation-free per message: a :class:`Frame` is numpy views on a preallocated
buffer (its own or a slot of a larger one).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from rtdst.lab.base import LabError

KINDS = ("disp", "vel", "accel", "force", "time")
ID_STRUCT = struct.Struct("<11i")
ID_BYTES = ID_STRUCT.size  # 44
DEFAULT_DATA_SIZE = 256  # OF_Network_dataSize
MAX_DATA_SIZE = 1 << 20  # refuse absurd announcements (8 MiB per message)
MAX_UDP_DATAGRAM = 9126
UDP_HELLO = b"a"
UDP_REPLY = b"b"
WIRE_DOUBLE = np.dtype("<f8")


class Action(IntEnum):
    """``OF_RemoteTest_*`` (OpenFresco ``FrescoGlobals.h``)."""

    OPEN = 1
    SETUP = 2
    SET_TRIAL_RESPONSE = 3
    EXECUTE = 4
    COMMIT_STATE = 5
    GET_DAQ_RESPONSE = 6
    GET_DISP = 7
    GET_VEL = 8
    GET_ACCEL = 9
    GET_FORCE = 10
    GET_TIME = 11
    GET_INITIAL_STIFF = 12
    GET_TANGENT_STIFF = 13
    GET_DAMP = 14
    GET_MASS = 15
    SHUTDOWN = 98
    DIE = 99


#: actions the server answers with one ``dataSize`` vector
REPLIES = frozenset(range(Action.GET_DAQ_RESPONSE, Action.GET_MASS + 1))
_KNOWN = frozenset(int(a) for a in Action)
#: ``getDisp`` … ``getTime`` → the daq kind each one fills
SINGLE_GET = {Action.GET_DISP: "disp", Action.GET_VEL: "vel", Action.GET_ACCEL: "accel",
              Action.GET_FORCE: "force", Action.GET_TIME: "time"}


class ProtocolError(LabError):
    """A message that does not follow the SimApp protocol (short, oversized, garbled)."""


class HandshakeMismatch(ProtocolError):
    """The sizes a client announced are not the ones the other side expects."""


def required_data_size(ctrl: tuple[int, ...], daq: tuple[int, ...],
                       minimum: int = DEFAULT_DATA_SIZE) -> int:
    """Smallest ``dataSize`` holding the action + ctrl vectors and the daq vectors."""
    return max(int(minimum), 1 + sum(ctrl), sum(daq))


@dataclass(frozen=True)
class Sizes:
    """The ID message: ``ctrl`` and ``daq`` sizes per kind (disp, vel, accel, force, time)."""

    ctrl: tuple[int, int, int, int, int]
    daq: tuple[int, int, int, int, int]
    data_size: int

    def __post_init__(self) -> None:
        for name in ("ctrl", "daq"):
            sizes = tuple(int(s) for s in getattr(self, name))
            if len(sizes) != 5:
                raise ProtocolError(f"size{name.capitalize()} needs 5 entries ({', '.join(KINDS)})"
                                    f", got {len(sizes)}")
            if any(s < 0 for s in sizes):
                raise ProtocolError(f"negative size{name.capitalize()} {sizes}")
            object.__setattr__(self, name, sizes)
        if not 0 < self.data_size <= MAX_DATA_SIZE:
            raise ProtocolError(f"dataSize {self.data_size} outside 1 … {MAX_DATA_SIZE}")
        need = required_data_size(self.ctrl, self.daq, 1)
        if self.data_size < need:
            raise ProtocolError(f"dataSize {self.data_size} cannot hold the vectors (needs "
                                f"≥ {need} = max(1 + Σ sizeCtrl, Σ sizeDaq))")

    @classmethod
    def of(cls, ctrl, daq, minimum: int = DEFAULT_DATA_SIZE) -> Sizes:
        """Sizes with the smallest ``dataSize`` ≥ ``minimum`` that holds them."""
        ctrl, daq = tuple(ctrl), tuple(daq)
        return cls(ctrl, daq, required_data_size(ctrl, daq, minimum))

    def encode(self) -> bytes:
        return ID_STRUCT.pack(*self.ctrl, *self.daq, self.data_size)

    @classmethod
    def decode(cls, data: bytes | bytearray | memoryview) -> Sizes:
        if len(data) != ID_BYTES:
            raise ProtocolError(f"ID message of {len(data)} bytes, expected {ID_BYTES} "
                                "(11 int32)")
        v = ID_STRUCT.unpack(bytes(data))
        return cls(v[0:5], v[5:10], v[10])

    @property
    def nbytes(self) -> int:
        return 8 * self.data_size

    def ctrl_slices(self) -> dict[str, slice]:
        """Where each ctrl vector sits in a client → server message (after the action)."""
        return _slices(self.ctrl, 1)

    def daq_slices(self) -> dict[str, slice]:
        """Where each daq vector sits in a server → client reply."""
        return _slices(self.daq, 0)

    def mismatch(self, expected: Sizes) -> str:
        """Empty if the vector sizes agree, else a text naming each difference."""
        parts = [f"size{side.capitalize()}[{kind}] = {got} (expected {want})"
                 for side in ("ctrl", "daq")
                 for kind, got, want in zip(KINDS, getattr(self, side), getattr(expected, side),
                                            strict=True) if got != want]
        return "; ".join(parts)

    def describe(self) -> str:
        c = ", ".join(f"{k} {s}" for k, s in zip(KINDS, self.ctrl, strict=True) if s)
        d = ", ".join(f"{k} {s}" for k, s in zip(KINDS, self.daq, strict=True) if s)
        return f"ctrl [{c or 'none'}], daq [{d or 'none'}], dataSize {self.data_size}"


def _slices(sizes: tuple[int, ...], start: int) -> dict[str, slice]:
    out = {}
    at = start
    for kind, n in zip(KINDS, sizes, strict=True):
        out[kind] = slice(at, at + n)
        at += n
    return out


class Frame:
    """One ``dataSize`` message: ``raw`` (its bytes), ``view`` (a memoryview of them),
    ``values`` (a float64 view) and per-kind views ``ctrl[kind]`` / ``daq[kind]``.

    Its own preallocated buffer, or (``buffer``, ``offset``) a slot of a larger one — the
    client's three-message send, the server's inbox — so that messages are encoded and
    decoded in place, never copied."""

    __slots__ = ("ctrl", "daq", "raw", "sizes", "values", "view")

    def __init__(self, sizes: Sizes, buffer: bytearray | None = None, offset: int = 0) -> None:
        self.sizes = sizes
        nb = sizes.nbytes
        self.raw = bytearray(nb) if buffer is None else buffer
        if offset < 0 or offset + nb > len(self.raw):
            raise ValueError(f"a {nb}-byte frame at {offset} does not fit a "
                             f"{len(self.raw)}-byte buffer")
        self.view = memoryview(self.raw)[offset:offset + nb]
        self.values = np.frombuffer(self.raw, dtype=WIRE_DOUBLE, count=sizes.data_size,
                                    offset=offset)
        self.ctrl = {k: self.values[s] for k, s in sizes.ctrl_slices().items()}
        self.daq = {k: self.values[s] for k, s in sizes.daq_slices().items()}

    def set_action(self, action: int) -> None:
        self.values[0] = float(action)

    def action(self) -> int:
        """The action of a received message; :class:`ProtocolError` when garbled/unknown."""
        return decode_action(float(self.values[0]))


def decode_action(value: float) -> int:
    """The action code in ``value``; a non-integral, non-finite or unknown one is an error."""
    if not math.isfinite(value) or value != math.floor(value):
        raise ProtocolError(f"garbled message: action {value!r} is not an integer")
    code = int(value)
    if code not in _KNOWN:
        raise ProtocolError(f"unknown action {code} (SimApp actions: 1–15, 98, 99)")
    return code
