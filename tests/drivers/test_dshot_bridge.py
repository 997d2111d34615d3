"""The DShot bridge: the framed protocol byte for byte, the reference firmware's logic, and
the host driver against the firmware running on a pseudo-terminal (drivers.bridge_protocol,
drivers/bridge/dshot_bridge.py, drivers.dshot_serial, drivers.fakes.bridge)."""

from __future__ import annotations

import math
import time

import pytest

from drivers import dshot, open_driver
from drivers.bridge_protocol import (
    STATUS_BIDIRECTIONAL,
    STATUS_CONFIGURED,
    STATUS_FAILSAFE,
    BridgeType,
    HostType,
    ReplyParser,
    bridge_frame,
    config_frame,
    crc16,
    host_frame,
)
from drivers.fakes.bridge import FakeBridge, load_firmware

firmware = load_firmware()

OUTPUT_BYTES = bytes.fromhex("a5 01 07 01 c9 82 0f 00 06 06 ee ff fc 85")
TELEMETRY_BYTES = bytes.fromhex("5a 81 07 06 25 d5 0e 00 00 00 00 00 51 29 05 00 00 00 00 00 ab 29")


# --- the wire format


def test_both_crc_implementations_give_the_ccitt_false_check_value():
    assert crc16(b"123456789") == 0x29B1
    assert firmware.crc16(b"123456789") == 0x29B1
    assert firmware.crc16(OUTPUT_BYTES[:12]) == crc16(OUTPUT_BYTES[:12]) == 0x85FC


def test_an_output_frame_is_sync_type_seq_flags_four_packets_and_crc():
    frame = host_frame(HostType.OUTPUT, 7, 1, (0x82C9, 0x000F, 0x0606, 0xFFEE))
    assert frame == OUTPUT_BYTES


def test_a_config_frame_carries_rate_failsafe_and_interval():
    assert config_frame(1, 600, True, 100, 1000) == bytes.fromhex(
        "a5 03 01 01 58 02 64 00 e8 03 00 00 58 06")


def test_a_telemetry_reply_is_sync_type_seq_status_four_words_and_crc():
    assert bridge_frame(BridgeType.TELEMETRY, 7, 0x06, (0xED525, 0, 0x52951, 0)) == TELEMETRY_BYTES
    assert firmware.reply(firmware.TELEMETRY, 7, 0x06, (0xED525, 0, 0x52951, 0)) == TELEMETRY_BYTES


def test_the_firmware_parser_reads_host_frames_and_skips_noise_and_corruption():
    parser = firmware.HostParser()
    corrupt = bytearray(OUTPUT_BYTES)
    corrupt[5] ^= 0x40
    frames = parser.feed(b"\x00\xa5\x13" + bytes(corrupt) + OUTPUT_BYTES[:5])
    assert frames == []
    assert parser.feed(OUTPUT_BYTES[5:]) == [(1, 7, 1, (0x82C9, 0x000F, 0x0606, 0xFFEE))]
    assert parser.rejected > 0


def test_the_host_parser_reads_bridge_replies_split_anywhere_and_skips_noise():
    parser = ReplyParser()
    stream = b"\x5a\x00junk" + TELEMETRY_BYTES + TELEMETRY_BYTES
    replies = []
    for i in range(0, len(stream), 5):
        replies += parser.feed(stream[i:i + 5])
    assert [(r.kind, r.seq, r.status, r.words) for r in replies] == \
        [(BridgeType.TELEMETRY, 7, 6, (0xED525, 0, 0x52951, 0))] * 2
    assert parser.rejected_bytes == 6


# --- the firmware's decisions (BridgeCore), without hardware

STOP = dshot.frame(0)


def configured(now=0, bidirectional=False):
    core = firmware.BridgeCore()
    frame = firmware.HostParser().feed(config_frame(1, 600, bidirectional, 100, 1000))[0]
    (ack,) = core.handle(frame, now)
    assert ReplyParser().feed(ack)[0].kind is BridgeType.ACK
    return core


def error_code(replies) -> int:
    (reply,) = ReplyParser().feed(b"".join(replies))
    assert reply.kind is BridgeType.ERROR
    return reply.words[0]


def test_the_bridge_sends_nothing_and_refuses_outputs_until_configured():
    core = firmware.BridgeCore()
    assert core.next_packets(0) is None
    assert error_code(core.handle((HostType.OUTPUT, 1, 0, (STOP,) * 4), 0)) == firmware.ERR_NOT_CONFIGURED


def test_a_bad_config_is_refused():
    core = firmware.BridgeCore()
    assert error_code(core.handle((HostType.CONFIG, 1, 0, (500, 100, 1000, 0)), 0)) == \
        firmware.ERR_BAD_CONFIG


def test_the_bridge_repeats_the_last_packets_until_the_failsafe_timeout_then_stops():
    core = configured()
    packets = (dshot.frame(1046),) * 4
    assert core.handle((HostType.OUTPUT, 2, 0, packets), 1000) == []
    assert core.next_packets(1050) == list(packets)
    assert core.next_packets(1100) == list(packets)
    assert core.next_packets(1101) == [STOP] * 4 and core.status() & STATUS_FAILSAFE


def test_a_packet_with_a_bad_checksum_stops_every_output():
    core = configured()
    core.handle((HostType.OUTPUT, 2, 0, (dshot.frame(1046),) * 4), 0)
    assert error_code(core.handle((HostType.OUTPUT, 3, 0, (0x82C7,) * 4), 1)) == firmware.ERR_BAD_PACKET
    assert core.next_packets(2) == [STOP] * 4


def test_bidirectional_mode_expects_inverted_checksums_and_stops_with_0x000f():
    core = configured(bidirectional=True)
    assert core.next_packets(0) == [0x000F] * 4
    assert error_code(core.handle((HostType.OUTPUT, 2, 0, (dshot.frame(1046),) * 4), 1)) == \
        firmware.ERR_BAD_PACKET


def test_a_burst_goes_out_exactly_its_repeat_count_then_acks_and_stops():
    core = configured()
    command = dshot.command_packet(dshot.Command.SPIN_DIRECTION_REVERSED)
    assert core.handle((HostType.BURST, 9, 10, (command, STOP, STOP, STOP)), 0) == []
    sent, acks = [], []
    for tick in range(15):
        acks += ReplyParser().feed(b"".join(core.after_transmit(None)))
        sent.append(core.next_packets(tick))
    assert [p[0] for p in sent].count(command) == 10 and sent[10:] == [[STOP] * 4] * 5
    assert [(a.kind, a.seq, a.words[0]) for a in acks] == [(BridgeType.ACK, 9, HostType.BURST)]


def test_a_telemetry_request_is_answered_once_with_the_captured_words():
    core = configured(bidirectional=True)
    core.handle((HostType.OUTPUT, 5, 1, (0x000F,) * 4), 0)
    (reply,) = ReplyParser().feed(b"".join(core.after_transmit([1, 2, 3, 4])))
    assert (reply.kind, reply.seq, reply.words) == (BridgeType.TELEMETRY, 5, (1, 2, 3, 4))
    assert reply.status & STATUS_CONFIGURED and reply.status & STATUS_BIDIRECTIONAL
    assert core.after_transmit([1, 2, 3, 4]) == []


# --- the host driver against the firmware on a pty


@pytest.fixture
def bridge():
    with FakeBridge() as b:
        yield b


def test_writes_reach_the_escs_as_exact_packets_on_the_ports_of_each_motor(bridge):
    with open_driver(f"dshot+serial://{bridge.port}?ports=3,2,1,0") as motors:
        motors.arm()
        motors.write([388.8889, 100.0, 750.0, math.nan])      # 1046, 246, 2047, stop
        expected = (STOP, dshot.frame(2047), dshot.frame(246), dshot.frame(1046))
        assert bridge.wait_for(lambda b: b.sent and b.sent[-1] == expected)
        assert expected == (0x0000, 0xFFEE, 0x1EC3, 0x82C6)
    assert bridge.wait_for(lambda b: b.sent[-1] == (STOP,) * 4)


def test_bidirectional_telemetry_comes_back_as_rotor_speeds_in_motor_order(bridge):
    with open_driver(f"dshot+serial://{bridge.port}?bidir=1&poles=14&ports=1,0,3,2") as motors:
        assert motors.rotor_speeds() == pytest.approx([math.nan] * 4, nan_ok=True)
        motors.arm()
        speeds = [200.0, 388.8889, 600.0, 745.0]
        deadline = time.monotonic() + 2
        measured = None
        while time.monotonic() < deadline:
            motors.write(speeds)
            time.sleep(0.003)
            measured = motors.rotor_speeds()
            if not any(math.isnan(w) for w in measured) and measured[3] > 700:
                break
        assert measured == pytest.approx(speeds, rel=5e-3)
        assert motors.backend.telemetry_errors == 0
        assert bridge.sent[-1][0] & 0xF == (~(bridge.sent[-1][0] >> 4 ^ bridge.sent[-1][0] >> 8
                                              ^ bridge.sent[-1][0] >> 12) & 0xF)   # inverted csum


def test_corrupted_telemetry_is_counted_and_ignored(bridge):
    with open_driver(f"dshot+serial://{bridge.port}?bidir=1") as motors:
        motors.arm()
        bridge.corrupt_replies = 8                               # two whole replies
        deadline = time.monotonic() + 2
        while motors.backend.telemetry_errors < 8 and time.monotonic() < deadline:
            motors.write([400.0] * 4)
            time.sleep(0.003)
            motors.rotor_speeds()
        assert motors.backend.telemetry_errors == 8
        assert all(math.isnan(w) or w == pytest.approx(400.0, rel=5e-3) for w in motors.rotor_speeds())


def test_a_special_command_goes_ten_times_to_one_port_and_is_refused_while_armed(bridge):
    with open_driver(f"dshot+serial://{bridge.port}") as motors:
        motors.arm()
        with pytest.raises(RuntimeError, match="only while disarmed"):
            motors.special_command(dshot.Command.SPIN_DIRECTION_REVERSED, motors=(3,))
        motors.disarm()
        motors.special_command(dshot.Command.SPIN_DIRECTION_REVERSED, motors=(3,))
        command = dshot.command_packet(dshot.Command.SPIN_DIRECTION_REVERSED)
        assert [s[2] for s in bridge.sent].count(command) == 10
        assert all(s[0] == s[1] == s[3] == STOP for s in bridge.sent)
        assert bridge.sent[-1] == (STOP,) * 4


def test_the_bridge_stops_the_motors_when_the_host_goes_silent(bridge):
    motors = open_driver(f"dshot+serial://{bridge.port}?failsafe_ms=50")
    motors.arm()
    motors.write([500.0] * 4)
    assert bridge.wait_for(lambda b: b.sent and b.sent[-1][0] != STOP)
    assert bridge.wait_for(lambda b: b.sent[-1] == (STOP,) * 4 and b.core.failsafe, timeout_s=1.0)
    motors.close()


def test_a_bridge_that_never_answers_is_an_os_error_at_start():
    with FakeBridge(answer=False) as silent, pytest.raises(OSError, match="no answer from the DShot bridge"):
        open_driver(f"dshot+serial://{silent.port}?failsafe_ms=100", calibration=None)


def test_an_unknown_dshot_rate_or_odd_pole_count_is_refused(bridge):
    with pytest.raises(ValueError, match="150, 300, 600, 1200"):
        open_driver(f"dshot+serial://{bridge.port}?rate=500")
    with pytest.raises(ValueError, match="even number of poles"):
        open_driver(f"dshot+serial://{bridge.port}?poles=13")
