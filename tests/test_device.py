"""The device library without processes: wire format, unit conversions, clamping, pacing."""
from __future__ import annotations

import math
import struct
import time
import zlib

import pytest

from fmu_src.device import protocol
from fmu_src.device.backend import SensorReading, clamp_voltage, counts_of, rate_counts_of
from fmu_src.device.pacing import Schedule
from fmu_src.device.udp import DeviceError, parse_address


def test_command_round_trip_and_its_mac():
    """A command carries its session's nonce and a MAC keyed by the secret, never the secret:
    the MAC holds for that secret only, and for these bytes only (a voltage changed and the
    checksum redone, as a forger on the wire would, breaks it)."""
    token, nonce = bytes(range(16)), b"n" * 16
    packet = protocol.encode_command(7, 1.5, -2.25, enable=True, zero_encoders=True, token=token,
                                     nonce=nonce)
    assert len(packet) == 10 + 49 + 4
    kind, seq, (sent_nonce, vp, vy, flags, mac) = protocol.decode(packet)
    assert (kind, seq, sent_nonce, vp, vy) == (protocol.COMMAND, 7, nonce, 1.5, -2.25)
    assert flags == protocol.FLAG_ENABLE | protocol.FLAG_ZERO_ENCODERS
    assert token not in packet and len(mac) == protocol.MAC_SIZE
    assert protocol.command_is_signed_by(packet, token)
    assert not protocol.command_is_signed_by(packet, b"\xff" * 16)
    forged = _resealed(packet[:26] + struct.pack("<d", 24.0) + packet[34:-4])
    assert protocol.decode(forged)[2][1] == 24.0 and not protocol.command_is_signed_by(forged, token)
    replayed_in_another_session = protocol.encode_command(7, 1.5, -2.25, True, True, token=token,
                                                          nonce=b"m" * 16)
    assert replayed_in_another_session[-20:-4] != mac  # the MAC covers the nonce
    hello = protocol.decode(protocol.encode_hello(3))
    assert hello == (protocol.HELLO, 3, None)
    assert protocol.decode(protocol.encode_challenge(4, nonce)) == (protocol.CHALLENGE, 4, (nonce,))


def test_sensor_and_status_round_trip():
    packet = protocol.encode_sensors(3, 9, 720, -1024, 11.5, -3.0, 0.25, 24.0, -1.0, True, False)
    kind, seq, payload = protocol.decode(packet)
    assert (kind, seq) == (protocol.SENSORS, 3)
    assert payload == (9, 720, -1024, 11.5, -3.0, 0.25, 24.0, -1.0, protocol.FLAG_ENABLE)
    kind, _, status = protocol.decode(protocol.encode_status(4, {"accepted": 2}))
    assert kind == protocol.STATUS and status == {"accepted": 2}
    assert protocol.decode(protocol.encode_status_request(5)) == (protocol.STATUS_REQUEST, 5, None)


def _resealed(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


GOOD = protocol.encode_command(1, 1.0, 1.0, True)


@pytest.mark.parametrize("packet, reason", [
    (b"x" * (protocol.MAX_PACKET + 1), "oversized"),
    (b"A2\x01", "short"),
    (_resealed(b"ZZ" + GOOD[2:-4]), "foreign"),
    (_resealed(GOOD[:2] + b"\x07" + GOOD[3:-4]), "version"),
    (GOOD[:-5] + GOOD[-4:], "length"),
    (GOOD[:-1] + bytes([GOOD[-1] ^ 0xFF]), "checksum"),
    (_resealed(GOOD[:3] + b"\x09" + GOOD[4:-4]), "type"),
    (_resealed(GOOD[:8] + struct.pack("<H", 16) + GOOD[10:-5]), "length"),
])
def test_every_malformed_packet_is_rejected_with_its_reason(packet, reason):
    with pytest.raises(protocol.ProtocolError) as info:
        protocol.decode(packet)
    assert info.value.reason == reason


def test_a_status_nested_too_deep_is_rejected_not_raised():
    """1,000 '[' is valid in length, past the JSON parser's recursion: a ProtocolError like
    any malformed status, never a RecursionError out of the client."""
    packet = protocol._pack(protocol.STATUS, 1, b"[" * 1000)
    with pytest.raises(protocol.ProtocolError) as info:
        protocol.decode(packet)
    assert info.value.reason == "type"


def test_counts_to_radians():
    """Pitch 2880 and yaw 4096 counts per revolution; rates in counts/s."""
    reading = SensorReading(720, 1024, 2880.0, -4096.0)
    theta, psi, theta_dot, psi_dot = reading.angles()
    assert theta == pytest.approx(math.pi / 2) and psi == pytest.approx(math.pi / 2)
    assert theta_dot == pytest.approx(2 * math.pi) and psi_dot == pytest.approx(-2 * math.pi)
    assert counts_of(math.pi / 2, -math.pi) == (720, -2048)
    assert counts_of(0.5 * 2 * math.pi / 2880 + 1e-12, 0.0) == (1, 0)  # rounds to nearest
    assert rate_counts_of(2 * math.pi, 2 * math.pi) == pytest.approx((2880.0, 4096.0))


def test_clamp_voltage():
    assert clamp_voltage(100.0, 30.0) == 24.0  # the amplifier's limit beats a higher v_max
    assert clamp_voltage(-7.0, 5.0) == -5.0
    assert clamp_voltage(3.0, 5.0) == 3.0
    assert clamp_voltage(math.nan, 5.0) == 0.0
    assert clamp_voltage(math.inf, 24.0) == 24.0


def test_address_parsing():
    assert parse_address("") == ("127.0.0.1", 18960)
    assert parse_address("127.0.0.1:5000") == ("127.0.0.1", 5000)
    assert parse_address(":5001") == ("127.0.0.1", 5001)
    for bad in ("127.0.0.1:http", "127.0.0.1:70000"):
        with pytest.raises(DeviceError, match="port"):
            parse_address(bad)


def test_schedule_is_absolute():
    """Deadline k is start + k*period: a late step shortens the next wait instead of
    shifting the grid, and arriving after a deadline is reported as a miss."""
    period = 0.02  # long enough that a busy machine does not make the test miss by itself
    schedule = Schedule(period)
    for k in range(1, 4):
        arrival, lateness = schedule.wait(k)
        assert arrival <= 0.0 and lateness >= 0.0
        assert time.perf_counter() >= schedule.start + k * period
    time.sleep(2.5 * period)  # overrun: deadlines 4 and 5 pass during the sleep
    arrival, _ = schedule.wait(4)
    assert arrival > 1.0 * period
    arrival, _ = schedule.wait(8)  # back on the original grid, not shifted by the overrun
    assert arrival <= 0.0
    assert time.perf_counter() >= schedule.start + 8 * period
