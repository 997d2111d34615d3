"""DShot packets, special commands and the bidirectional GCR reply, bit for bit (drivers.dshot)."""

from __future__ import annotations

import math

import pytest

from drivers import dshot

# --- packets: the binding test vectors, as Betaflight's prepareDshotPacket builds them


@pytest.mark.parametrize("value, telemetry, bidirectional, packet", [
    (48, False, False, 0x0606),
    (1046, False, False, 0x82C6),
    (1046, True, False, 0x82D7),
    (2047, False, False, 0xFFEE),
    (1046, False, True, 0x82C9),
])
def test_frame_gives_the_betaflight_packet(value, telemetry, bidirectional, packet):
    assert dshot.frame(value, telemetry=telemetry, bidirectional=bidirectional) == packet


def test_frame_of_zero_is_all_zeros_and_its_bidirectional_checksum_is_inverted():
    assert dshot.frame(0) == 0x0000
    assert dshot.frame(0, bidirectional=True) == 0x000F


def test_checksum_is_the_xor_of_the_three_nibbles_for_every_value():
    for value in range(2048):
        for telemetry in (False, True):
            packet = dshot.frame(value, telemetry)
            data = packet >> 4
            assert packet & 0xF == (data ^ data >> 4 ^ data >> 8) & 0xF
            assert dshot.frame(value, telemetry, True) & 0xF == ~(packet & 0xF) & 0xF


@pytest.mark.parametrize("value", [-1, 2048, 10.5])
def test_frame_refuses_values_outside_eleven_bits(value):
    with pytest.raises(ValueError, match="0..2047"):
        dshot.frame(value)


def test_unframe_returns_value_and_telemetry_bit_and_rejects_a_bad_checksum():
    assert dshot.unframe(0x82D7) == (1046, True)
    assert dshot.unframe(0x82C9, bidirectional=True) == (1046, False)
    with pytest.raises(ValueError, match="bad checksum"):
        dshot.unframe(0x82C7)


# --- special commands


def test_settings_commands_are_repeated_ten_times_and_save_waits_35_ms():
    for command in (dshot.Command.SPIN_DIRECTION_1, dshot.Command.SPIN_DIRECTION_REVERSED,
                    dshot.Command.MODE_3D_ON, dshot.Command.MODE_3D_OFF):
        assert dshot.command_timing(command) == (10, 0.001)
    assert dshot.command_timing(dshot.Command.SAVE_SETTINGS) == (10, 0.035)


def test_beacons_are_sent_once_and_followed_by_100_ms():
    assert dshot.command_timing(dshot.Command.BEACON3) == (1, 0.100)
    assert dshot.command_timing(dshot.Command.ESC_INFO) == (1, 0.012)


def test_command_packets_carry_the_telemetry_bit():
    # SPIN_DIRECTION_REVERSED = 21: (21 << 1 | 1) = 0x02B, csum 0^2^B = 9
    assert dshot.command_packet(dshot.Command.SPIN_DIRECTION_REVERSED) == 0x02B9
    assert dshot.command_packet(dshot.Command.SPIN_DIRECTION_REVERSED, bidirectional=True) == 0x02B6


# --- bidirectional telemetry: a hand-derived reply
#
# electrical period 1000 us -> exponent 1, mantissa 500: value 0b001_111110100 = 0x3F4
# checksum ~(3 ^ F ^ 4) & F = 7                       -> word 0x3F47
# GCR 3 -> 10011, F -> 01111, 4 -> 11101, 7 -> 10111   -> 0x9BFB7
# NRZI: start bit 0, the level flips at every 1        -> 0 11101 10101 01001 00101


HAND_WORD21 = 0b0_11101_10101_01001_00101


def test_a_1000_us_period_encodes_to_the_hand_derived_reply():
    assert dshot.period_value(1000) == 0x3F4
    assert dshot.telemetry_word(0x3F4) == 0x3F47
    assert dshot.gcr_encode(0x3F47) == 0x9BFB7
    assert dshot.nrzi_encode(0x9BFB7) == HAND_WORD21
    assert dshot.encode_reply(1000) == HAND_WORD21


def test_the_hand_derived_reply_decodes_to_the_rotor_speed_of_a_14_pole_motor():
    # 1000 us electrical period = 1000 Hz electrical = 1000/7 Hz mechanical
    assert dshot.nrzi_decode(HAND_WORD21) == 0x9BFB7
    assert dshot.gcr_decode(0x9BFB7) == 0x3F47
    assert dshot.decode_value(HAND_WORD21) == 0x3F4
    assert dshot.erpm(0x3F4) == pytest.approx(60_000)
    assert dshot.decode_reply(HAND_WORD21, pole_count=14) == pytest.approx(2 * math.pi * 1000 / 7)


def test_a_stopped_motor_reads_zero():
    assert dshot.decode_reply(dshot.encode_reply(None), 14) == 0.0


def test_every_period_round_trips_to_its_representable_value():
    for period in (1, 100, 511, 512, 513, 1527, 4000, 20000, 65000):
        value = dshot.period_value(period)
        decoded = dshot.value_period_us(dshot.decode_value(dshot.encode_reply(period)))
        assert decoded == dshot.value_period_us(value)
        assert 0 <= period - decoded < (1 << (value >> 9))          # only low bits dropped


def test_every_twelve_bit_value_round_trips_through_gcr_and_nrzi():
    for value in range(0x1000):
        word21 = dshot.encode_reply_value(value)
        assert word21 == dshot.nrzi_encode(dshot.gcr_encode(dshot.telemetry_word(value)))
        assert word21 >> 20 == 0
        assert dshot.decode_value(word21) == value


def test_rotor_speed_round_trips_within_the_period_resolution():
    for omega in (105.0, 388.9, 588.0, 749.0):
        reply = dshot.encode_reply(dshot.period_for_speed_us(omega, 14))
        assert dshot.decode_reply(reply, 14) == pytest.approx(omega, rel=4e-3)


def test_every_single_flipped_level_of_the_hand_derived_reply_is_rejected():
    for bit in range(20):
        assert dshot.decode_value(HAND_WORD21 ^ (1 << bit)) is None, bit


def test_fewer_than_one_percent_of_single_level_flips_slip_through_gcr_and_checksum():
    # a 4-bit checksum cannot catch everything: over all 4096 values, 384 of the 81920
    # single flips decode to another valid value (0.47 %)
    slipped = sum(dshot.decode_value(dshot.encode_reply_value(v) ^ (1 << b)) is not None
                  for v in range(0x1000) for b in range(20))
    assert slipped == 384


def test_a_reply_whose_gcr_is_valid_but_checksum_wrong_is_rejected():
    corrupt = dshot.nrzi_encode(dshot.gcr_encode(0x3F46))         # checksum 6, not 7
    assert dshot.gcr_decode(dshot.nrzi_decode(corrupt)) == 0x3F46
    assert dshot.decode_reply(corrupt, 14) is None


def test_a_reply_without_its_start_bit_is_rejected():
    assert dshot.decode_value(HAND_WORD21 | (1 << 20)) is None
