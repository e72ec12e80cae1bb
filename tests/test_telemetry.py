"""run.rrd read back with rerun's own tool, and the web viewer opened in a headless browser."""

import re
import shutil
import subprocess
import urllib.parse
from pathlib import Path

import numpy as np
import pytest

from mecanum_hil.deploy.record.columns import TRACE_COLUMNS
from mecanum_hil.deploy.record.outputs import RunDirectory
from mecanum_hil.deploy.record.telemetry import (
    Telemetry,
    footprint,
    rerun_executable,
    wheel_outlines,
)
from mecanum_hil.deploy.runs.lockstep import InProcessRun
from mecanum_hil.deploy.tools.simulate import integrate
from mecanum_hil.mecanum import config
from tests.conftest import scenario_data

EXPECTED = {
    "/world/robot/footprint", "/world/robot/heading", "/world/robot/wheels",
    "/world/odometry_robot/footprint", "/world/path/desired", "/world/path/actual",
    "/world/path/odometry", "/world/zones", "/errors/position", "/errors/orientation",
    "/velocity/v1", "/velocity/v2", "/input/u3", "/mode/requested", "/mode/active", "/events",
    *(f"/wheels/{kind}/{w}" for kind in ("cmd", "meas") for w in ("fl", "fr", "rr", "rl")),
    "/velocity/v1_meas", "/velocity/v2_meas", "/errors/odometry_drift",
    *(f"/plant/{k}/{w}" for k in ("slip", "roller", "power") for w in ("fl", "fr", "rr", "rl")),
}  # fmt: skip


def iso_seconds(text):
    """Seconds of an ISO-8601 duration as rerun prints it (P0D, PT12.34S, PT1M2.5S)."""
    if text == "P0D":
        return 0.0
    match = re.fullmatch(r"PT(?:(\d+)H)?(?:(\d+)M)?(?:([\d.]+)S)?", text)
    hours, minutes, seconds = (float(g) if g else 0.0 for g in match.groups())
    return 3600 * hours + 60 * minutes + seconds


def rrd_print(path):
    result = subprocess.run(
        [rerun_executable(), "rrd", "print", "-vvv", str(path)],
        capture_output=True,
        text=True,
        check=True,
    )
    return result.stdout


def state_changes(printed, entity):
    """(sim_time, state) rows of a StateChange entity in `rerun rrd print -vvv` output."""
    changes = []
    for block in printed.split("Chunk(")[1:]:
        if f"- {entity} -" not in block.splitlines()[0] or "StateChange:state" not in block:
            continue
        for time, state in re.findall(r"┆ (P[0-9A-Z.]+)\s+┆ \[([a-z-]+)\]", block):
            changes.append((iso_seconds(time), state))
    return sorted(changes)


@pytest.fixture(scope="module")
def hil_recording(tmp_path_factory):
    data = scenario_data(
        duration=12.0, settle_time=6.0, sigma={"initial": 0, "switches": [[4.0, 1], [8.0, 0]]}
    )
    scenario = config.validate(data)
    out = RunDirectory(tmp_path_factory.mktemp("rrd"))
    out.begin()
    summary = InProcessRun(scenario, out, noise=False, operator=False).run()
    return out.path / "run.rrd", summary


def test_recording_verifies_and_holds_every_entity(hil_recording):
    path, _ = hil_recording
    subprocess.run(
        [rerun_executable(), "rrd", "verify", str(path)], capture_output=True, check=True
    )
    printed = rrd_print(path)
    entities = set(re.findall(r"- (/[A-Za-z0-9_/]+) -", printed))
    assert entities >= EXPECTED, EXPECTED - entities
    assert "Blueprint" in printed  # the layout travels with the recording


def test_mode_state_changes_are_at_the_switch_times(hil_recording):
    path, summary = hil_recording
    printed = rrd_print(path)
    active = state_changes(printed, "/mode/active")
    expected = [(0.0, "dexterous")] + [
        (s["t_active"], "dexterous" if s["to"] == 1 else "energy-saving")
        for s in summary["switches"]
    ]
    assert len(active) == len(expected) >= 4
    for (t, state), (t_expected, state_expected) in zip(active, expected, strict=True):
        assert state == state_expected and t == pytest.approx(t_expected, abs=1e-6)
    requested = state_changes(printed, "/mode/requested")
    assert [(round(t, 6), s) for t, s in requested] == [
        (0.0, "energy-saving"),
        (4.0, "dexterous"),
        (8.0, "energy-saving"),
    ]


def find_browser():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def test_web_viewer_serves_a_page_on_loopback_that_renders(tmp_path):
    browser = find_browser()
    if browser is None:
        pytest.skip("no Chromium on this machine (.ci/run installs Debian's chromium)")
    playwright = pytest.importorskip("playwright.sync_api")
    scenario = config.validate(
        scenario_data(duration=6.0, settle_time=1.0, sigma={"initial": 0, "switches": [[2.0, 1]]})
    )
    rows, events, _ = integrate(scenario, noise=False)
    telemetry = Telemetry(tmp_path / "run.rrd", scenario, TRACE_COLUMNS, "web", "web viewer test")
    try:
        for row in rows:
            telemetry.write(row)
        telemetry.events(events)
        telemetry.close()
        url = telemetry.url
        page_url = urllib.parse.urlparse(url)
        assert page_url.hostname == "127.0.0.1"
        assert (
            urllib.parse.urlparse(
                urllib.parse.parse_qs(page_url.query)["url"][0].replace("rerun+", "")
            ).hostname
            == "127.0.0.1"
        )
        flags = [
            *(
                "--no-sandbox",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
            ),
            *("--disable-component-update", "--disable-sync", "--use-angle=swiftshader"),
            "--enable-unsafe-swiftshader",
        ]
        with playwright.sync_playwright() as driver:
            chromium = driver.chromium.launch(executable_path=browser, args=flags, headless=True)
            try:
                page = chromium.new_page(viewport={"width": 1280, "height": 800})
                # Nothing but loopback: the viewer's own outside fetches are refused here.
                page.route(
                    "**/*",
                    lambda route: (
                        route.continue_()
                        if urllib.parse.urlparse(route.request.url).hostname in ("127.0.0.1", None)
                        else route.abort()
                    ),
                )
                page.goto(url, wait_until="load", timeout=60_000)
                page.wait_for_selector("canvas", timeout=60_000)
                shot = tmp_path / "viewer.png"
                for _ in range(60):
                    page.wait_for_timeout(1000)
                    page.screenshot(path=str(shot))
                    if rendered(shot):
                        break
                assert rendered(shot), "the viewer did not draw its panels"
            finally:
                chromium.close()
    finally:
        telemetry.close_viewer()


def rendered(path: Path) -> bool:
    """The viewer's panels are drawn: many distinct colours, not a blank or loading page."""
    import matplotlib.image

    pixels = (matplotlib.image.imread(path)[:, :, :3] * 255).astype(np.uint8).reshape(-1, 3)
    return len(np.unique(pixels, axis=0)) > 200


def test_outlines_are_placed_at_each_pose():
    poses = np.array([[1.0, 2.0, np.pi / 2], [0.0, 0.0, 0.0]])
    outline = footprint(poses, 0.5, 0.25)
    assert outline.shape == (2, 5, 2)
    np.testing.assert_allclose(outline[0, 0], [1.0 - 0.25, 2.0 + 0.5], atol=1e-12)
    np.testing.assert_allclose(
        outline[1, :4], [[0.5, 0.25], [-0.5, 0.25], [-0.5, -0.25], [0.5, -0.25]]
    )
    np.testing.assert_array_equal(outline[:, 0], outline[:, 4])  # closed
    wheels = wheel_outlines(poses, 0.5, 0.25, 0.1).reshape(2, 4, 5, 2)
    centres = wheels[1, :, :4].mean(axis=1)  # wheel order FL, FR, RR, RL at the origin
    np.testing.assert_allclose(centres, [[0.5, 0.25], [0.5, -0.25], [-0.5, -0.25], [-0.5, 0.25]])
