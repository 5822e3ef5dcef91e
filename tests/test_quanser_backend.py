"""The Quanser SDK backend against a stand-in of ``quanser.hardware`` (tests/standins).

No Quanser SDK or hardware exists here: these tests check the calls the backend makes (their
order, channels, buffers) and its error handling, not the Aero 2 itself.
"""
from __future__ import annotations

import math
import sys

import pytest

from fmu_src.device.backend import DeviceError
from fmu_src.device.quanser import QLABS_BOARD_ID, QuanserBackend

SHUTDOWN = ["write_analog", "write_digital", "watchdog_stop", "watchdog_clear", "close"]


@pytest.fixture
def device(hw):
    """An opened backend (timeout 0.1 s, v_max 18 V) with the open() calls forgotten."""
    backend = QuanserBackend("", watchdog_timeout=0.1, v_max=18.0)
    backend.open()
    hw.CALLS.clear()
    yield backend
    backend.safe_stop()


def names(hw) -> list[str]:
    return [name for name, _ in hw.CALLS]


def calls_of(hw, name: str) -> list[tuple]:
    return [args for n, args in hw.CALLS if n == name]


# open


def test_open_sequence(hw):
    backend = QuanserBackend("", watchdog_timeout=0.1, v_max=18.0)
    backend.open()
    assert backend.name == "quanser"
    assert hw.CALLS == [
        ("open", ("quanser_aero2_usb", "0")),
        ("watchdog_clear", ()),  # a watchdog expired in an earlier run would block output
        ("write_analog", ([0, 1], 2, [0.0, 0.0])),
        ("write_digital", ([0, 1], 2, [0, 0])),
        ("set_encoder_counts", ([2, 3], 2, [0, 0])),
        ("watchdog_set_analog_expiration_state", ([0, 1], 2, [0.0, 0.0])),
        ("watchdog_set_digital_expiration_state", ([0, 1], 2, [hw.DigitalState.LOW] * 2)),
    ]  # the watchdog starts with the first enabled exchange, not before
    backend.safe_stop()


def test_open_without_zeroing_encoders(hw):
    backend = QuanserBackend("", 0.1, 18.0, zero_encoders=False)
    backend.open()
    assert "set_encoder_counts" not in names(hw)
    backend.safe_stop()


def test_qlabs_address_passes_through(hw):
    backend = QuanserBackend(QLABS_BOARD_ID, 0.1, 18.0)
    backend.open()
    assert hw.CALLS[0] == ("open", ("quanser_aero2_usb", "0@tcpip://localhost:18950"))
    backend.safe_stop()


def test_open_refused_by_the_board(hw):
    hw.FAIL["open"] = "board not found"
    backend = QuanserBackend("", 0.1, 18.0)
    with pytest.raises(DeviceError, match="open failed: board not found"):
        backend.open()
    assert names(hw) == ["open"]  # nothing was opened, so nothing to stop
    with pytest.raises(DeviceError, match="device closed"):
        backend.exchange(0.0, 0.0)


def test_open_failing_after_the_card_opened_shuts_it_down(hw):
    hw.FAIL["watchdog_set_analog_expiration_state"] = "watchdog not supported"
    backend = QuanserBackend("", 0.1, 18.0)
    with pytest.raises(DeviceError, match="watchdog_set_analog_expiration_state failed: "
                                          "watchdog not supported"):
        backend.open()
    assert names(hw)[-len(SHUTDOWN):] == SHUTDOWN


def test_sdk_missing_says_how_to_install(monkeypatch):
    for name in [n for n in sys.modules if n.startswith("quanser.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "quanser", None)  # `import quanser` now fails
    with pytest.raises(DeviceError) as info:
        QuanserBackend("", 0.1, 18.0).open()
    message = str(info.value)
    assert "Quanser SDK is not installed" in message
    assert "not on PyPI" in message and "pip-install" in message and "quanser_sdk" in message


# exchange


def test_exchange_reads_pitch_and_yaw_and_converts(hw, device):
    hw.ENCODER_COUNTS.update({2: 720, 3: 1024})
    hw.OTHER_VALUES.update({14002: 2880.0, 14003: -4096.0})
    reading = device.exchange(0.0, 0.0, enable=False)
    assert [(n, a[:2]) for n, a in hw.CALLS] == [  # disabled: no watchdog yet
        ("read_encoder", ([2, 3], 2)),
        ("read_other", ([14002, 14003], 2)),
        ("write_analog", ([0, 1], 2)),
    ]
    assert (reading.pitch_counts, reading.yaw_counts) == (720, 1024)
    assert (reading.pitch_rate, reading.yaw_rate) == (2880.0, -4096.0)
    assert math.isnan(reading.timestamp)
    assert reading.angles() == pytest.approx((math.pi / 2, math.pi / 2, 2 * math.pi, -2 * math.pi))
    assert device.stats.exchanges == 1
    assert 0.0 <= device.round_trip() < 1.0


@pytest.mark.parametrize("v_max, asked, written", [
    (18.0, (5.0, -7.5), [5.0, -7.5]),
    (10.0, (12.0, -3.0), [10.0, -3.0]),
    (10.0, (-50.0, 50.0), [-10.0, 10.0]),
    (30.0, (100.0, -100.0), [24.0, -24.0]),  # the amplifier's 24 V, whatever v_max says
    (18.0, (math.nan, 2.0), [0.0, 2.0]),     # never drive on garbage
])
def test_exchange_clamps_voltages(hw, v_max, asked, written):
    backend = QuanserBackend("", 0.1, v_max)
    backend.open()
    hw.CALLS.clear()
    backend.exchange(*asked)
    assert calls_of(hw, "write_analog") == [([0, 1], 2, written)]
    backend.safe_stop()


def test_disabled_exchange_writes_zero_volts(hw, device):
    device.exchange(5.0, -5.0, enable=False)
    assert calls_of(hw, "write_analog") == [([0, 1], 2, [0.0, 0.0])]


def test_enables_written_only_on_change(hw, device):
    device.exchange(0.0, 0.0, enable=False)  # already disabled by open(): no write
    assert calls_of(hw, "write_digital") == []
    device.exchange(1.0, 1.0)
    device.exchange(2.0, 2.0)
    assert calls_of(hw, "write_digital") == [([0, 1], 2, [1, 1])]
    device.exchange(0.0, 0.0, enable=False)
    device.exchange(0.0, 0.0, enable=False)
    assert calls_of(hw, "write_digital") == [([0, 1], 2, [1, 1]), ([0, 1], 2, [0, 0])]
    # Started by the first enabled exchange, reloaded by every exchange after it.
    assert names(hw).count("watchdog_start") == 1
    assert names(hw).count("watchdog_reload") == 3
    assert device.stats.exchanges == 5


# shutdown


def test_safe_stop_sequence(hw, device):
    device.exchange(6.0, -6.0)  # motors live: safe_stop must zero and disable them
    hw.CALLS.clear()
    device.safe_stop()
    assert hw.CALLS == [
        ("write_analog", ([0, 1], 2, [0.0, 0.0])),
        ("write_digital", ([0, 1], 2, [0, 0])),
        ("watchdog_stop", ()),
        ("watchdog_clear", ()),
        ("close", ()),
    ]


def test_safe_stop_twice_and_before_open_is_harmless(hw, device):
    QuanserBackend("", 0.1, 18.0).safe_stop()
    device.safe_stop()
    device.safe_stop()
    assert names(hw) == SHUTDOWN


def test_safe_stop_tries_every_call_and_never_raises(hw, device):
    hw.FAIL.update({name: "device unplugged" for name in SHUTDOWN})
    device.safe_stop()
    assert names(hw) == SHUTDOWN


def test_exchange_after_safe_stop_raises(device):
    device.safe_stop()
    with pytest.raises(DeviceError, match="device closed"):
        device.exchange(0.0, 0.0)


@pytest.mark.parametrize("failing", ["watchdog_reload", "read_encoder", "read_other",
                                     "write_analog", "write_digital"])
def test_failure_mid_run_stops_the_device(hw, device, failing):
    device.exchange(1.0, 1.0)  # enabled: the watchdog runs from here on
    device.exchange(0.0, 0.0, enable=False)
    hw.FAIL[failing] = "USB transfer failed"
    hw.CALLS.clear()
    with pytest.raises(DeviceError, match=f"{failing} failed: USB transfer failed"):
        device.exchange(3.0, 3.0)  # enabling again: write_digital is part of this exchange
    assert names(hw)[0] == "watchdog_reload"
    assert hw.CALLS[-len(SHUTDOWN):][0] == ("write_analog", ([0, 1], 2, [0.0, 0.0]))
    assert names(hw)[-len(SHUTDOWN):] == SHUTDOWN
    with pytest.raises(DeviceError, match="device closed"):
        device.exchange(0.0, 0.0)


def test_expired_watchdog_stops_the_device(hw, device):
    device.exchange(1.0, 1.0)
    hw.WATCHDOG_EXPIRED = True
    hw.CALLS.clear()
    with pytest.raises(DeviceError, match="watchdog expired"):
        device.exchange(1.0, 1.0)
    assert names(hw) == ["watchdog_reload", *SHUTDOWN]


def test_watchdog_starts_with_the_first_enabled_exchange(hw, device):
    """Not at open: a host may pause between initialisation and its first step."""
    device.exchange(0.0, 0.0, enable=False)
    assert "watchdog_start" not in names(hw)
    hw.CALLS.clear()
    device.exchange(2.0, 2.0)
    assert names(hw) == ["watchdog_start", "read_encoder", "read_other", "write_analog",
                         "write_digital"]
    assert calls_of(hw, "watchdog_start") == [(0.1,)]


def test_reopen_resets_stats_and_releases_the_old_card(hw, device):
    device.exchange(0.0, 0.0, enable=False)
    hw.CALLS.clear()
    device.open()
    assert names(hw)[:len(SHUTDOWN) + 1] == [*SHUTDOWN, "open"]
    assert device.stats.exchanges == 0
