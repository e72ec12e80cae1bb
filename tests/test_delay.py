"""The bus's round trip as start-up measures it, against what the compensation assumes."""

from __future__ import annotations

import pytest

from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.mecanum import config
from tests.conftest import CONFIG


def run(faults, seed):
    data = config.shortened(config.load(CONFIG / "circle.yaml"), 6.0).model_dump(mode="json")
    data["faults"] = faults
    data["noise"]["seed"] = seed
    return InProcessRun(config.validate(data), None, noise=True, operator=False).run()


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_feedback_delay_the_compensation_does_not_assume_is_said(seed):
    quiet = run(None, seed)
    assert quiet["round_trip"] == pytest.approx(0.01) and quiet["warnings"] == []
    late = run({"delay": 0.1, "direction": "to_host", "seed": seed}, seed)
    assert late["round_trip"] == pytest.approx(0.11)
    assert len(late["warnings"]) == 1 and "round trip is 110 ms" in late["warnings"][0]
    # a few milliseconds, as a real bus has, are not
    assert run({"delay": 0.004, "seed": seed}, seed)["warnings"] == []
