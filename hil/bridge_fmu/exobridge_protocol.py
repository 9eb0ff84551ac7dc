"""Wire protocol between the UdpBridge FMU and an external controller (hil/PROTOCOL.md).

One UDP datagram each way per communication step, fixed size, little-endian, CRC-32 last:

    request  (bridge -> controller), 64 bytes:  "<4sBBHIdd4dI"
        magic "EXO1" | version 1 | type 1 | flags (bit 0: reset) | seq u32 |
        t (communication point, s) | h (size of the step that ended at t, s) |
        shoulder.THM, elbow.THM, shoulder.TL, elbow.TL (N.m) | crc32
    reply    (controller -> bridge), 64 bytes:  "<4sBBHI2d4dI"
        magic "EXO1" | version 1 | type 2 | status (bit 0: saturated, bit 1: fault) | seq u32
        (echo) | shoulder.U, elbow.U (V) | shoulder.Kp, shoulder.Kd, elbow.Kp, elbow.Kd
        (NaN if not provided) | crc32
    ping / pong: type 3 / 4, same layout as request / reply with zero payload.

The CRC-32 is zlib's (IEEE 802.3, reflected, init and final xor 0xFFFFFFFF) over all bytes
before it. No Python-specific encoding: a microcontroller implements it with a packed struct.
"""
import math
import struct
import zlib

MAGIC = b"EXO1"
VERSION = 1
REQUEST, REPLY, PING, PONG = 1, 2, 3, 4
FLAG_RESET = 1
STATUS_SATURATED, STATUS_FAULT = 1, 2

_REQ = struct.Struct("<4sBBHIdd4d")
_REP = struct.Struct("<4sBBHI2d4d")
_CRC = struct.Struct("<I")
REQUEST_SIZE = _REQ.size + _CRC.size
REPLY_SIZE = _REP.size + _CRC.size
assert REQUEST_SIZE == REPLY_SIZE == 64


class ProtocolError(ValueError):
    """A datagram that is not a valid message of this protocol."""


def _seal(body: bytes) -> bytes:
    return body + _CRC.pack(zlib.crc32(body) & 0xFFFFFFFF)


def _open(data: bytes, size: int, what: str) -> bytes:
    if len(data) != size:
        raise ProtocolError(f"{what}: {len(data)} bytes, expected {size}")
    body, (crc,) = data[:-4], _CRC.unpack(data[-4:])
    if zlib.crc32(body) & 0xFFFFFFFF != crc:
        raise ProtocolError(f"{what}: CRC mismatch")
    if body[:4] != MAGIC:
        raise ProtocolError(f"{what}: bad magic {body[:4]!r}")
    if body[4] != VERSION:
        raise ProtocolError(f"{what}: protocol version {body[4]}, expected {VERSION}")
    return body


def pack_request(seq, t, h, THM1, THM2, TL1, TL2, flags=0, kind=REQUEST) -> bytes:
    return _seal(_REQ.pack(MAGIC, VERSION, kind, flags, seq, t, h, THM1, THM2, TL1, TL2))


def unpack_request(data: bytes):
    """-> (kind, flags, seq, t, h, (THM1, THM2, TL1, TL2)); raises ProtocolError."""
    _, _, kind, flags, seq, t, h, *values = _REQ.unpack(_open(data, REQUEST_SIZE, "request"))
    if kind not in (REQUEST, PING):
        raise ProtocolError(f"request: message type {kind} is not a request or ping")
    return kind, flags, seq, t, h, tuple(values)


def pack_reply(seq, U1, U2, gains=(math.nan,) * 4, status=0, kind=REPLY) -> bytes:
    return _seal(_REP.pack(MAGIC, VERSION, kind, status, seq, U1, U2, *gains))


def unpack_reply(data: bytes):
    """-> (kind, status, seq, (U1, U2), gains); raises ProtocolError."""
    _, _, kind, status, seq, U1, U2, *gains = _REP.unpack(_open(data, REPLY_SIZE, "reply"))
    if kind not in (REPLY, PONG):
        raise ProtocolError(f"reply: message type {kind} is not a reply or pong")
    return kind, status, seq, (U1, U2), tuple(gains)
