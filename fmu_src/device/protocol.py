"""The UDP wire format between the HIL slave and the project's Aero 2 emulator.

Every packet is one datagram, little-endian::

    offset size field
    0      2    magic b"A2"
    2      1    version (2)
    3      1    type: 1 command, 2 sensors, 3 status request, 4 status
    4      4    sequence number, uint32 (the sender's; starts at 1, increases by 1)
    8      2    payload length, bytes
    10     n    payload
    10+n   4    CRC-32 (zlib) of bytes 0 .. 10+n-1

Payloads:

- command (33 bytes) ``<16sddB``: the session secret (16 bytes: the emulator acts only on
  commands that carry its own, see ``cosim/hil/emulator.py``), front and rear motor voltage
  (V, float64), flags (bit 0: motors enabled, bit 1: set the encoders to zero before this
  command, bit 2: release, the client is done: 0 V, and another client may connect at once).
- sensors (57 bytes) ``<IiidddddB``: sequence number of the command answered, pitch and yaw
  encoder counts (int32; 2880 and 4096 per revolution), pitch and yaw rate (counts/s,
  float64), device time of the sample (s), voltages applied to the front and rear motors
  (V), flags (bit 0: motors enabled, bit 1: the watchdog zeroed the motors since this
  client's previous command).
- status request: empty. It needs no secret, does not feed the watchdog, and is answered
  at most 200 times a second (the rest are dropped and counted).
- status: UTF-8 JSON object of the device's counters (see ``cosim/hil/emulator.py``).

The emulator acts on a command only if its secret matches (else "unauthorized"), it comes
from the session's address while a session is held (else "other_client"), and its sequence
number is above the last one accepted from that address (else "stale"); per-address state
is kept for the last 1,024 addresses only. A status reply says whether a session is held,
never by which address.

A datagram longer than :data:`MAX_PACKET`, with another magic, version, length or checksum,
or of an unknown type is rejected by :func:`decode` with a :class:`ProtocolError` whose
``reason`` is the counter it belongs to.
"""
from __future__ import annotations

import json
import struct
import zlib
from typing import Any

MAGIC = b"A2"
VERSION = 2
"""2: commands carry the session secret."""
TOKEN_SIZE = 16
"""Bytes of the session secret."""
COMMAND, SENSORS, STATUS_REQUEST, STATUS = 1, 2, 3, 4
MAX_PACKET = 1024
"""Longest datagram either side accepts, bytes."""
FLAG_ENABLE = 0x01
FLAG_ZERO_ENCODERS = 0x02
FLAG_RELEASE = 0x04
FLAG_WATCHDOG_EXPIRED = 0x02

_HEADER = struct.Struct("<2sBBIH")
_CRC = struct.Struct("<I")
_COMMAND = struct.Struct("<16sddB")
_SENSORS = struct.Struct("<IiidddddB")
_PAYLOADS = {COMMAND: _COMMAND, SENSORS: _SENSORS}
REASONS = ("oversized", "short", "foreign", "version", "length", "checksum", "type")
"""Why a datagram is rejected (each is a drop counter of the emulator)."""


class ProtocolError(ValueError):
    """A datagram that is not a valid packet; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def _pack(kind: int, seq: int, payload: bytes) -> bytes:
    head = _HEADER.pack(MAGIC, VERSION, kind, seq & 0xFFFFFFFF, len(payload)) + payload
    return head + _CRC.pack(zlib.crc32(head))


def encode_command(seq: int, Vp: float, Vy: float, enable: bool,
                   zero_encoders: bool = False, release: bool = False,
                   token: bytes = bytes(TOKEN_SIZE)) -> bytes:
    """A command packet: apply (Vp, Vy) V, motors enabled or not, under the session secret
    ``token`` (TOKEN_SIZE bytes; the default, all zeros, is no emulator's)."""
    flags = ((FLAG_ENABLE if enable else 0) | (FLAG_ZERO_ENCODERS if zero_encoders else 0)
             | (FLAG_RELEASE if release else 0))
    return _pack(COMMAND, seq, _COMMAND.pack(token, Vp, Vy, flags))


def encode_sensors(seq: int, answered: int, pitch_counts: int, yaw_counts: int,
                   pitch_rate: float, yaw_rate: float, timestamp: float,
                   applied_p: float, applied_y: float, enabled: bool,
                   watchdog_expired: bool) -> bytes:
    """A sensor packet answering command ``answered``."""
    flags = (FLAG_ENABLE if enabled else 0) | (FLAG_WATCHDOG_EXPIRED if watchdog_expired else 0)
    return _pack(SENSORS, seq, _SENSORS.pack(answered, pitch_counts, yaw_counts, pitch_rate,
                                             yaw_rate, timestamp, applied_p, applied_y, flags))


def encode_status_request(seq: int) -> bytes:
    """A status request (does not feed the watchdog)."""
    return _pack(STATUS_REQUEST, seq, b"")


def encode_status(seq: int, status: dict[str, Any]) -> bytes:
    """A status packet carrying ``status`` as JSON."""
    return _pack(STATUS, seq, json.dumps(status, separators=(",", ":")).encode("utf-8"))


def decode(packet: bytes) -> tuple[int, int, Any]:
    """(type, sequence number, payload) of a datagram.

    The payload is a tuple of the fields above for command and sensor packets, None for a
    status request and a dict for a status packet.

    Raises
    ------
    ProtocolError
        For anything but a well-formed packet of this protocol.
    """
    size = len(packet)
    if size > MAX_PACKET:
        raise ProtocolError("oversized", f"datagram of {size} bytes exceeds {MAX_PACKET}")
    if size < _HEADER.size + _CRC.size:
        raise ProtocolError("short", f"datagram of {size} bytes is shorter than a header")
    magic, version, kind, seq, length = _HEADER.unpack_from(packet)
    if magic != MAGIC:
        raise ProtocolError("foreign", f"magic {magic!r} is not {MAGIC!r}")
    if version != VERSION:
        raise ProtocolError("version", f"protocol version {version}, expected {VERSION}")
    if size != _HEADER.size + length + _CRC.size:
        raise ProtocolError("length", f"payload length {length} does not match a {size}-byte datagram")
    body_end = _HEADER.size + length
    (crc,) = _CRC.unpack_from(packet, body_end)
    if crc != zlib.crc32(packet[:body_end]):
        raise ProtocolError("checksum", "CRC-32 mismatch")
    payload = packet[_HEADER.size:body_end]
    layout = _PAYLOADS.get(kind)
    if layout is not None:
        if length != layout.size:
            raise ProtocolError("length", f"type {kind} needs a {layout.size}-byte payload, got {length}")
        return kind, seq, layout.unpack(payload)
    if kind == STATUS_REQUEST:
        return kind, seq, None
    if kind == STATUS:
        try:
            return kind, seq, json.loads(payload.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
            # RecursionError: JSON nested deeper than the parser goes ('[' x 1000)
            raise ProtocolError("type", "status payload is not JSON") from None
    raise ProtocolError("type", f"unknown packet type {kind}")
