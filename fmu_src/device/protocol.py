"""The UDP wire format between the HIL slave and the project's Aero 2 emulator.

Every packet is one datagram, little-endian::

    offset size field
    0      2    magic b"A2"
    2      1    version (3)
    3      1    type: 1 command, 2 sensors, 3 status request, 4 status, 5 hello, 6 challenge
    4      4    sequence number, uint32 (the sender's; starts at 1, increases by 1)
    8      2    payload length, bytes
    10     n    payload
    10+n   4    CRC-32 (zlib) of bytes 0 .. 10+n-1

Payloads:

- hello (empty): a client asks for a session; the emulator answers with a challenge.
- challenge (16 bytes): the session nonce, fresh for each session the emulator opens.
- command (49 bytes) ``<16sddB16s>``: the session nonce, front and rear motor voltage (V,
  float64), flags (bit 0: motors enabled, bit 1: set the encoders to zero before this
  command, bit 2: release, the client is done: 0 V, and another client may connect at
  once), and the MAC: HMAC-SHA256 keyed by the session secret over the header and the
  payload before it, its first 16 bytes (:func:`command_mac`). The secret itself is never
  on the wire: a command proves that its sender knows it, for this session (the nonce), at
  this sequence number and with these voltages.
- sensors (57 bytes) ``<IiidddddB``: sequence number of the command answered, pitch and yaw
  encoder counts (int32; 2880 and 4096 per revolution), pitch and yaw rate (counts/s,
  float64), device time of the sample (s), voltages applied to the front and rear motors
  (V), flags (bit 0: motors enabled, bit 1: the watchdog zeroed the motors since this
  client's previous command).
- status request: empty. It needs no secret, does not feed the watchdog, and is answered
  at most 200 times a second (the rest are dropped and counted).
- status: UTF-8 JSON object of the device's counters (see ``cosim/hil/emulator.py``).

The emulator acts on a command only if its MAC is right (else "unauthorized"), its nonce
is the one the emulator gave that address for the current session (else "old_session": a
command of an ended session, replayed), it comes from the session's address while a
session is held (else "other_client"), and its sequence number is above the last one
accepted from that address (else "stale"); per-address state is kept for the last 1,024
addresses only. A status reply says whether a session is held, never by which address.

A datagram longer than :data:`MAX_PACKET`, with another magic, version, length or checksum,
or of an unknown type is rejected by :func:`decode` with a :class:`ProtocolError` whose
``reason`` is the counter it belongs to.
"""
from __future__ import annotations

import hashlib
import hmac
import json
import struct
import zlib
from typing import Any

MAGIC = b"A2"
VERSION = 3
"""3: commands carry a MAC keyed by the session secret, bound to a session's nonce (2
carried the secret itself)."""
TOKEN_SIZE = 16
"""Bytes of the session secret."""
NONCE_SIZE = 16
"""Bytes of a session nonce."""
MAC_SIZE = 16
"""Bytes of a command's MAC (HMAC-SHA256, truncated: 128 bits)."""
COMMAND, SENSORS, STATUS_REQUEST, STATUS, HELLO, CHALLENGE = 1, 2, 3, 4, 5, 6
MAX_PACKET = 1024
"""Longest datagram either side accepts, bytes."""
FLAG_ENABLE = 0x01
FLAG_ZERO_ENCODERS = 0x02
FLAG_RELEASE = 0x04
FLAG_WATCHDOG_EXPIRED = 0x02

_HEADER = struct.Struct("<2sBBIH")
_CRC = struct.Struct("<I")
_COMMAND = struct.Struct("<16sddB16s")
_SENSORS = struct.Struct("<IiidddddB")
_CHALLENGE = struct.Struct("<16s")
_PAYLOADS = {COMMAND: _COMMAND, SENSORS: _SENSORS, CHALLENGE: _CHALLENGE}
REASONS = ("oversized", "short", "foreign", "version", "length", "checksum", "type")
"""Why a datagram is rejected (each is a drop counter of the emulator)."""


class ProtocolError(ValueError):
    """A datagram that is not a valid packet; ``reason`` is one of :data:`REASONS`."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def _pack(kind: int, seq: int, payload: bytes) -> bytes:
    return _seal(_HEADER.pack(MAGIC, VERSION, kind, seq & 0xFFFFFFFF, len(payload)) + payload)


def _seal(head: bytes) -> bytes:
    return head + _CRC.pack(zlib.crc32(head))


def command_mac(token: bytes, signed: bytes) -> bytes:
    """The MAC of a command: HMAC-SHA256 keyed by the session secret ``token`` over
    ``signed`` (the packet's header and payload up to the MAC), its first MAC_SIZE bytes."""
    return hmac.new(token, signed, hashlib.sha256).digest()[:MAC_SIZE]


def encode_command(seq: int, Vp: float, Vy: float, enable: bool,
                   zero_encoders: bool = False, release: bool = False,
                   token: bytes = bytes(TOKEN_SIZE), nonce: bytes = bytes(NONCE_SIZE)) -> bytes:
    """A command packet: apply (Vp, Vy) V, motors enabled or not, in the session ``nonce``
    (from the emulator's challenge), signed with the session secret ``token`` (TOKEN_SIZE
    bytes; the default, all zeros, is no emulator's)."""
    flags = ((FLAG_ENABLE if enable else 0) | (FLAG_ZERO_ENCODERS if zero_encoders else 0)
             | (FLAG_RELEASE if release else 0))
    unsigned = _pack(COMMAND, seq, _COMMAND.pack(nonce, Vp, Vy, flags, bytes(MAC_SIZE)))
    signed = unsigned[:_HEADER.size + _COMMAND.size - MAC_SIZE]
    return _seal(signed + command_mac(token, signed))


def command_is_signed_by(packet: bytes, token: bytes) -> bool:
    """Whether a command packet (already :func:`decode`-d) carries the MAC of ``token``
    (compared in constant time)."""
    end = _HEADER.size + _COMMAND.size
    return hmac.compare_digest(packet[end - MAC_SIZE:end],
                               command_mac(token, packet[:end - MAC_SIZE]))


def encode_hello(seq: int) -> bytes:
    """A hello: ask for a session's nonce."""
    return _pack(HELLO, seq, b"")


def encode_challenge(seq: int, nonce: bytes) -> bytes:
    """A challenge: the session ``nonce`` the commands of this session carry."""
    return _pack(CHALLENGE, seq, _CHALLENGE.pack(nonce))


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
    if kind in (STATUS_REQUEST, HELLO):
        if length:
            raise ProtocolError("length", f"type {kind} has no payload, got {length} bytes")
        return kind, seq, None
    if kind == STATUS:
        try:
            return kind, seq, json.loads(payload.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
            # RecursionError: JSON nested deeper than the parser goes ('[' x 1000)
            raise ProtocolError("type", "status payload is not JSON") from None
    raise ProtocolError("type", f"unknown packet type {kind}")
