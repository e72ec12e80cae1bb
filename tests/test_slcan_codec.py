"""The SLCAN line codec, the adapter's firmware and its paced bus: pure, no I/O."""

import contextlib

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mecanum_hil.deploy.slcan.adapter import SlcanAdapter, Status
from mecanum_hil.deploy.slcan.codec import (
    BEL,
    MAX_LINE,
    LineSplitter,
    SlcanError,
    format_frame,
    parse_command,
    parse_frame,
)
from mecanum_hil.deploy.slcan.wire import BusWire
from mecanum_hil.mecanum.protocol import frame_bits


@st.composite
def messages(draw):
    extended = draw(st.booleans())
    remote = draw(st.booleans())
    arbitration_id = draw(st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
    if remote:
        return can.Message(
            arbitration_id=arbitration_id,
            is_extended_id=extended,
            is_remote_frame=True,
            dlc=draw(st.integers(0, 8)),
        )
    data = draw(st.binary(max_size=8))
    return can.Message(arbitration_id=arbitration_id, is_extended_id=extended, data=data)


@given(messages())
def test_a_formatted_frame_parses_back_to_the_same_frame(message):
    line = format_frame(message)
    assert line.endswith(b"\r") and len(line) <= MAX_LINE
    parsed = parse_frame(line[:-1])
    assert parsed.equals(message, timestamp_delta=None)


def test_golden_lines():
    heartbeat = can.Message(
        arbitration_id=0x021, is_extended_id=False, data=bytes([0, 0, 0, 0, 8, 0, 0, 0])
    )
    assert format_frame(heartbeat) == b"t02180000000008000000\r"
    assert format_frame(heartbeat, timestamp_ms=60_001) == b"t021800000000080000000001\r"
    rtr = can.Message(arbitration_id=0x009, is_extended_id=False, is_remote_frame=True, dlc=8)
    assert format_frame(rtr) == b"r0098\r"
    extended = can.Message(arbitration_id=0x1ABCDE0F, is_extended_id=True, data=b"\x01\xff")
    assert format_frame(extended) == b"T1ABCDE0F201FF\r"
    assert parse_frame(b"t00D80000803F00000000").data == bytes.fromhex("0000803F00000000")


@pytest.mark.parametrize(
    ("line", "kind"),
    [
        (b"t12", "truncated"),  # the line ends inside the ID
        (b"t0D3", "truncated"),  # no DLC
        (b"t80012", "bad_id"),  # 11-bit ID above 0x7FF
        (b"T200000001AA", "bad_id"),  # 29-bit ID above 0x1FFFFFFF
        (b"t0019" + b"00" * 9, "bad_dlc"),
        (b"t00D8000080", "wrong_length"),  # DLC 8, three bytes
        (b"t00D100FF", "wrong_length"),
        (b"r0098AA", "wrong_length"),  # a remote frame with data
        (b"t0G18", "not_hex"),
        (b"t0011ZZ", "not_hex"),
        (b"S9", "bad_argument"),  # 83.3 kbit/s is not a Lawicel code
        (b"S", "bad_argument"),
        (b"s03", "bad_argument"),
        (b"Z2", "bad_argument"),
        (b"O1", "bad_argument"),
        (b"X", "unknown_command"),
        (b"\xff\xfeO", "garbage"),
        (b"t\x00018", "garbage"),
    ],
)
def test_malformed_lines_are_named(line, kind):
    with pytest.raises(SlcanError) as error:
        parse_command(line)
    assert error.value.kind == kind


@given(st.binary(max_size=64))
def test_no_line_crashes_the_parser(line):
    with contextlib.suppress(SlcanError):
        parse_command(line)


def test_lines_split_across_reads_and_an_overlong_line_reported_once():
    splitter = LineSplitter()
    assert splitter.feed(b"t0010") == []
    assert splitter.feed(b"\rO\r\n") == [b"t0010", b"O"]
    overlong = b"t" + b"0" * (MAX_LINE + 5)
    assert splitter.feed(overlong[:20]) == []
    assert splitter.feed(overlong[20:] + b"more\rV\r") == [None, b"V"]
    assert splitter.feed(b"\r") == [b""]


class Sent(list):
    def __call__(self, message, now):
        self.append((message, now))
        return True


def test_frames_refused_while_closed_and_settings_refused_while_open():
    sent = Sent()
    adapter = SlcanAdapter(1_000_000, sent)
    assert adapter.handle(b"t0010", 0.0) == BEL
    assert adapter.handle(b"F", 0.0) == BEL
    assert adapter.handle(b"C", 0.0) == BEL
    assert adapter.handle(b"S6", 0.0) == b"\r"
    assert adapter.handle(b"O", 0.0) == b"\r"
    assert adapter.handle(b"O", 0.0) == BEL
    assert adapter.handle(b"S8", 0.0) == BEL
    assert adapter.handle(b"Z1", 0.0) == BEL
    assert adapter.bitrate == 500_000
    assert adapter.handle(b"t0010", 0.5) == b"z\r"
    assert adapter.handle(b"R000000018", 0.5) == b"Z\r"
    assert [m.arbitration_id for m, _ in sent] == [0x001, 0x1]
    assert sent[1][0].is_remote_frame and sent[1][0].is_extended_id
    assert adapter.handle(b"C", 1.0) == b"\r"
    assert adapter.errors == {"closed": 3, "open": 3}


def test_version_serial_status_and_timestamps():
    adapter = SlcanAdapter(1_000_000, Sent())
    assert adapter.handle(b"V", 0.0) == b"V1013\r"
    assert adapter.handle(b"N", 0.0) == b"NMH01\r"
    assert adapter.handle(b"Z1", 0.0) == b"\r"
    assert adapter.handle(b"L", 0.0) == b"\r"
    assert adapter.handle(b"t0010", 0.0) == BEL  # listen-only
    frame = can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\xab")
    assert adapter.to_host(frame, 61.2346) == b"t7FF1AB" + b"%04X" % 1234 + b"\r"
    adapter.flag(Status.DATA_OVERRUN | Status.RX_FIFO_FULL)
    assert adapter.handle(b"F", 0.0) == b"F09\r"
    assert adapter.handle(b"F", 0.0) == b"F00\r"  # read clears the latched flags
    adapter.reset()
    assert adapter.to_host(frame, 0.0) is None  # closed after a reset


def test_custom_bit_timing_sets_the_bitrate():
    timing = can.BitTiming.from_sample_point(f_clock=8_000_000, bitrate=250_000, sample_point=87.5)
    adapter = SlcanAdapter(1_000_000, Sent())
    assert adapter.handle(b"s%02X%02X" % (timing.btr0, timing.btr1), 0.0) == b"\r"
    assert adapter.bitrate == 250_000


def test_the_wire_carries_frames_one_after_another_at_their_bit_time():
    wire = BusWire(lambda: 500_000, fifo=2, drive_queue=3)
    eight = can.Message(arbitration_id=0x00D, is_extended_id=False, data=bytes(8))
    empty = can.Message(arbitration_id=0x009, is_extended_id=False, is_remote_frame=True, dlc=8)
    assert wire.offer(eight, 1.0, to_host=False)
    assert wire.offer(empty, 1.0, to_host=True)
    assert wire.offer(eight, 1.0, to_host=False)
    t8, t0 = frame_bits(8) / 500_000, frame_bits(0) / 500_000
    assert wire.next_due() == pytest.approx(1.0 + t8)
    assert wire.due(1.0 + t8 + t0 / 2) == [(eight, False, pytest.approx(1.0 + t8))]
    arrived = wire.due(2.0)
    assert [to_host for _, to_host, _ in arrived] == [True, False]
    assert arrived[-1][2] == pytest.approx(1.0 + 2 * t8 + t0)
    for _ in range(3):
        assert wire.offer(eight, 2.0, to_host=True)
    assert not wire.offer(eight, 2.0, to_host=True)  # the drives' queue is full: lost
    assert wire.offer(eight, 2.0, to_host=False) and wire.offer(eight, 2.0, to_host=False)
    assert not wire.offer(eight, 2.0, to_host=False)  # the adapter's FIFO is full: refused
    assert wire.lost == {True: 1, False: 1}
