"""can.log: the recorder's batch path writes the lines the Message path writes, byte for byte."""

import can

from mecanum_hil.deploy.bus.buslog import BusLog

FRAMES = [
    # (timestamp, ID, extended, remote, rx, data)
    (0.25, 0x029, False, False, True, b"\x00\x00\x80\x3f\x00\x00\x00\x00"),
    (0.2, 0x00D, False, False, False, b"\x00\x00\x20\x41"),  # earlier than the first: clamped
    (0.5, 0x049, False, True, False, b""),
    (0.75, 0x1ABCDE, True, False, True, b"\x01"),
    (1.0, 0x001, False, False, True, b""),
]


def test_batch_lines_are_the_message_lines(tmp_path):
    one, many = BusLog(tmp_path / "one.log"), BusLog(tmp_path / "many.log")
    for t, can_id, extended, remote, rx, data in FRAMES:
        message = can.Message(
            timestamp=t,
            arbitration_id=can_id,
            is_extended_id=extended,
            is_remote_frame=remote,
            dlc=8 if remote else len(data),
            data=None if remote else data,
        )
        one.record(message, t, rx=rx)
    many.record_many(FRAMES[:2])
    many.record_many(FRAMES[2:])
    assert (one.frames, one.bits) == (many.frames, many.bits) == (5, one.bits)
    one.close()
    many.close()
    text = (tmp_path / "one.log").read_text()
    assert (tmp_path / "many.log").read_text() == text
    assert "(0.250000) can0 029#0000803F00000000 R\n(0.250000) can0 00D#" in text
