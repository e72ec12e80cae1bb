"""The start-up figure of docs/guest.md on this host: seconds from ``mecanum-hil controller``
to its first frame on the bus.

The host's kernel has no SocketCAN, so the bus is the simulated drives' own python-can-remote
server (``firmware-sim --serve``) and a third client listens on it; the guest suite measures
the same on vcan0 with candump (tests/guest/test_vcan_run.py). Run from the repository:

    .venv/bin/python docs/figures/first_frame.py [RUNS]
"""

from __future__ import annotations

import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can
import yaml

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.guest.conftest import SCENARIO  # noqa: E402

HIL = ROOT / ".venv" / "bin" / "mecanum-hil"
CLEAR_ERRORS = 0x18


def first_frame(where: Path) -> float:
    scenario = where / "scenario.yaml"
    scenario.write_text(yaml.safe_dump({**SCENARIO, "duration": 1.0, "bus": {}}))
    drives = subprocess.Popen(  # noqa: S603 (the project's own command)
        [HIL, "firmware-sim", scenario, "--serve"], stdout=subprocess.PIPE, text=True
    )
    try:
        assert drives.stdout is not None
        url = re.search(r"bus server on (\S+)", drives.stdout.readline())
        assert url is not None
        with can.Bus(interface="remote", channel=url.group(1)) as listener:
            launched = time.time()
            controller = subprocess.Popen(  # noqa: S603
                [HIL, "controller", scenario, "--interface", "remote", "--channel",
                 url.group(1), "--out", where / "run", "--operator-port", "0"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )  # fmt: skip
            while True:
                message = listener.recv(60.0)
                assert message is not None, "no frame from the controller"
                if message.arbitration_id & 0x1F == CLEAR_ERRORS:  # its first frame
                    seen = time.time()
                    break
            controller.wait(120)
        return seen - launched
    finally:
        drives.terminate()
        drives.wait(60)


def main() -> None:
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    figures = []
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as where:
            figures.append(first_frame(Path(where)))
    sys.stdout.write(
        f"command to first frame on the host, {runs} runs: median {statistics.median(figures):.2f}"
        f" s, min {min(figures):.2f} s, max {max(figures):.2f} s\n"
    )


if __name__ == "__main__":
    main()
