"""The run's records: a process's death, the run's summary as summary.json has it."""

from __future__ import annotations

import signal
import subprocess
import sys

from mecanum_hil.deploy.record.metrics import RUN_SUMMARY_KEYS
from mecanum_hil.deploy.reports import ProcessDeath, RunSummary


def test_a_child_killed_is_a_death_noticed_when_the_controller_stopped():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    assert ProcessDeath.of(child, "simulated drives") is None  # alive
    child.send_signal(signal.SIGKILL)
    child.wait()
    death = ProcessDeath.of(child, "simulated drives")
    assert death is not None
    assert death.noticed(2.5).as_dict() == {
        "process": "simulated drives", "pid": child.pid, "exit_status": -9,
        "cause": "killed by SIGKILL", "noticed_at": 2.5,
    }  # fmt: skip
    assert death.stop_reason("feedback stale") == (
        "process simulated drives died (killed by SIGKILL): feedback stale"
    )
    recorder = ProcessDeath("recorder", "the recorder process died (exit code 3)", noticed_at=1.0)
    assert list(recorder.as_dict()) == ["process", "cause", "noticed_at"]


def test_the_summary_says_the_death_the_lost_rows_and_its_extra_keys_last():
    figures = {"stop_reason": "feedback stale", "recording_lost": {"rows": 0, "frames": 0}}
    summary = RunSummary(
        figures,
        ProcessDeath("controller", "exit status 3", 12, 3, 1.5),
        trace_rows_lost=7,
        extra={"adapter": {"frames": 1}},
    ).as_dict()
    assert list(summary) == [*RUN_SUMMARY_KEYS, "adapter"]
    assert summary["stop_reason"] == "process controller died (exit status 3): feedback stale"
    assert summary["process_died"]["noticed_at"] == 1.5
    assert summary["recording_lost"] == {"rows": 0, "frames": 0, "trace_rows": 7}
    assert figures["stop_reason"] == "feedback stale"  # the session's figures are not edited
    plain = RunSummary(figures).as_dict()
    assert plain["process_died"] is None and plain["stop_reason"] == "feedback stale"
