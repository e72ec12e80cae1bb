"""The recorder: shared-memory rings and the process that writes what the control loop puts."""

import os

import can
import numpy as np
import pytest

from mecanum_hil.deploy.operator import OperatorServer
from mecanum_hil.deploy.record.outputs import read_trace
from mecanum_hil.deploy.record.recorder import RECORDER_NICE, Recorder
from mecanum_hil.deploy.record.rings import FRAME_DTYPE, SharedRing
from mecanum_hil.mecanum import config
from tests.conftest import scenario_data


def test_a_ring_hands_over_in_order_and_counts_what_did_not_fit():
    ring = SharedRing((float, (3,)), 4)
    reader = SharedRing((float, (3,)), 4, ring.name)
    try:
        assert [ring.put((i, 2 * i, 3 * i)) for i in range(6)] == [True] * 4 + [False] * 2
        assert ring.lost == 2
        batch = reader.take()
        assert batch.shape == (4, 3) and batch[:, 0].tolist() == [0, 1, 2, 3]
        assert reader.take().shape == (0, 3)
        # Taken records free their places; the ring wraps around.
        for i in range(10, 13):
            assert ring.put((i, 0, 0))
        assert reader.take()[:, 0].tolist() == [10, 11, 12]
    finally:
        reader.release()
        ring.release()


def test_frames_keep_their_flags_and_bytes():
    ring = SharedRing(FRAME_DTYPE, 8)
    try:
        ring.put((1.5, 0x02D, 1 | 2, 8, b"\x00\x00\x20\xc0\x00\x00\x80\x3e"))
        (record,) = ring.take()
        assert record["t"] == 1.5 and record["id"] == 0x02D and record["flags"] == 3
        assert bytes(record["data"]) == b"\x00\x00\x20\xc0\x00\x00\x80\x3e"
    finally:
        ring.release()


def test_the_recorder_process_writes_every_row_and_frame(tmp_path):
    scenario = config.validate(scenario_data())
    columns = ("t", "a", "b")
    recorder = Recorder(tmp_path, scenario, columns, "test", recording=False)
    assert recorder.process.is_alive() and recorder.process.pid is not None
    # background work: RECORDER_NICE levels below the run (19 at the most)
    mine = os.getpriority(os.PRIO_PROCESS, 0)
    theirs = os.getpriority(os.PRIO_PROCESS, recorder.process.pid)
    assert theirs == min(19, mine + RECORDER_NICE)
    for k in range(500):
        recorder.row((k * 0.01, k, -k))
        message = can.Message(
            arbitration_id=0x009 | (k % 4) << 5, data=k.to_bytes(8, "little"), is_extended_id=False
        )
        recorder.frame(message, k * 0.01, rx=k % 2 == 0)
    figures = recorder.close()
    assert figures["lost_rows"] == 0 and figures["lost_frames"] == 0
    assert figures["frames"] == 500 and not recorder.process.is_alive()
    read_columns, rows = read_trace(tmp_path / "trace.csv")
    assert read_columns == columns and rows.shape == (500, 3)
    assert np.array_equal(rows[:, 1], np.arange(500))
    logged = list(can.LogReader(tmp_path / "can.log"))
    assert len(logged) == 500
    assert [int.from_bytes(m.data, "little") for m in logged] == list(range(500))
    assert [m.is_rx for m in logged[:4]] == [True, False, True, False]
    assert logged[7].arbitration_id == 0x009 | 3 << 5 and logged[7].timestamp == pytest.approx(0.07)


def test_an_unthreaded_operator_server_answers_a_flood_a_budget_at_a_time():
    class Target:
        def request_mode(self, sigma):
            pass

        def pause(self):
            pass

        def resume(self):
            pass

        def status(self):
            return {"state": "running"}

    import socket
    import time

    server = OperatorServer(Target(), config.Operator(port=0))
    try:
        host, port = server.server_address[:2]
        with socket.create_connection((host, port), timeout=5) as sock:
            sock.sendall(b"STATUS\n" * 25)
            time.sleep(0.1)  # the lines are in the server's socket buffer before it serves
            sock.settimeout(0.2)
            per_round = []
            for _ in range(4):
                server.serve_until(time.monotonic() + 0.05, budget=10)
                received = b""
                try:
                    while True:
                        chunk = sock.recv(4096)
                        if not chunk:
                            break
                        received += chunk
                except TimeoutError:
                    pass
                lines = received.decode().splitlines()
                per_round.append(len(lines))
                assert set(lines) <= {'OK {"state":"running"}'}
            assert per_round == [10, 10, 5, 0]
            # A loop always late (a host too slow for it) still answers a line a period.
            sock.sendall(b"STATUS\n" * 3)
            time.sleep(0.1)
            late = []
            for _ in range(4):
                server.serve_until(time.monotonic() - 0.01)
                received = b""
                try:
                    while True:
                        received += sock.recv(4096)
                except TimeoutError:
                    pass
                late.append(len(received.decode().splitlines()))
            assert late == [1, 1, 1, 0]
    finally:
        server.close()
