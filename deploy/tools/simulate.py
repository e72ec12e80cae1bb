"""The offline closed loop: the law and the model integrated by scipy, no bus.

The supervisor decides once per control period (as on the robot); within a period the law is
evaluated continuously inside the ODE, so the designed error dynamics hold to the integrator's
tolerance. Actuation noise, when configured, is drawn at ``noise.step`` in the scenario's reading
(mecanum/noise.py) and its value at the start of each period is added to u over that period.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np
from scipy.integrate import solve_ivp

from mecanum_hil.controller.form import ModelForm
from mecanum_hil.controller.naive import NaiveSwitching
from mecanum_hil.controller.setup import build_law, build_supervisor
from mecanum_hil.controller.supervisor import Decision, ModeController, SwitchEvent, Target
from mecanum_hil.controller.trajectories import Reference, Sample, SigmaSchedule
from mecanum_hil.deploy.record.columns import TRACE_COLUMNS
from mecanum_hil.deploy.record.metrics import summarize
from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import SingularityError
from mecanum_hil.mecanum.kinematics import inverse
from mecanum_hil.mecanum.noise import noise_process

if TYPE_CHECKING:
    from mecanum_hil.deploy.record.outputs import RunDirectory

RTOL = 1e-10
ATOL = 1e-10

Rhs = Callable[[float, Sequence[float]], list[float]]


class ClosedLoop(Protocol):
    """What the simulator needs from a controller."""

    name: str

    def decide(self, t: float, x: list[float], requested: int, sample: Sample) -> Decision: ...

    def prepare(self, t: float, x: list[float], decision: Decision, sample: Sample) -> list[float]:
        """Set algebraic states (the naive law's direct velocities) before the period."""

    def inputs(self, x: Sequence[float], decision: Decision, sample: Sample) -> list[float]:
        """(u1, u2, u3) applied at (t, x), noise excluded."""

    def rhs(self, decision: Decision, noise: np.ndarray) -> Rhs: ...

    @property
    def events(self) -> list[SwitchEvent]: ...


class UnifiedLoop:
    """The unified law of Theorem 1 with the mode supervisor."""

    name = "unified"

    def __init__(
        self, scenario: config.Scenario, reference: Reference, model: ModelForm | None = None
    ) -> None:
        self.law = build_law(scenario, model)
        self.model = self.law.model
        self.supervisor = build_supervisor(scenario)
        self.mode = ModeController(self.law, self.supervisor)
        self.reference = reference

    @property
    def events(self) -> list[SwitchEvent]:
        return self.supervisor.events

    def inputs(self, x: Sequence[float], decision: Decision, sample: Sample) -> list[float]:
        return self.law.control(
            x, decision.sigma, (sample.x, sample.y), (decision.orientation(sample),)
        )

    def decide(self, t: float, x: list[float], requested: int, sample: Sample) -> Decision:
        return self.mode.step(t, x, requested, sample)[0]

    def prepare(self, t: float, x: list[float], decision: Decision, sample: Sample) -> list[float]:
        return x

    def rhs(self, decision: Decision, noise: np.ndarray) -> Rhs:
        n1, n2, n3 = (float(value) for value in noise)
        reference, dynamics = self.reference, self.model.dynamics

        def f(t: float, x: Sequence[float]) -> list[float]:
            u1, u2, u3 = self.inputs(x, decision, reference(t))
            return dynamics(t, x, (u1 + n1, u2 + n2, u3 + n3))

        return f


class NaiveLoop:
    """The baseline: contrUFull and contrUUnd switched directly on the requested sigma."""

    name = "naive"

    def __init__(
        self, scenario: config.Scenario, reference: Reference, model: ModelForm | None = None
    ) -> None:
        gains = scenario.gains
        self.law = NaiveSwitching(gains.position_p, gains.position_d, gains.orientation)
        self.reference = reference
        self._events: list[SwitchEvent] = []
        self._sigma: int | None = None

    @property
    def events(self) -> list[SwitchEvent]:
        return self._events

    def decide(self, t: float, x: list[float], requested: int, sample: Sample) -> Decision:
        if self._sigma is not None and requested != self._sigma:
            self._events.append(SwitchEvent(t, t, self._sigma, requested, "requested"))
        self._sigma = requested
        return Decision(requested, Target.REFERENCE)

    def prepare(self, t: float, x: list[float], decision: Decision, sample: Sample) -> list[float]:
        x = list(x)
        if decision.sigma == 1:
            x[3], x[4], _ = self.law.dexterous(x, sample)
        else:
            x[4] = 0.0  # the jump of v2 that the unified law avoids
        return x

    def inputs(self, x: Sequence[float], decision: Decision, sample: Sample) -> list[float]:
        if decision.sigma == 1:
            return [0.0, 0.0, self.law.dexterous(x, sample)[2]]
        dv1, v3 = self.law.energy_saving(x, sample)
        return [dv1, 0.0, v3]

    def rhs(self, decision: Decision, noise: np.ndarray) -> Rhs:
        n1, n3 = float(noise[0]), float(noise[2])
        reference, law = self.reference, self.law
        if decision.sigma == 1:

            def dexterous(t: float, x: Sequence[float]) -> list[float]:
                v1, v2, v3 = law.dexterous(x, reference(t))
                c, s = math.cos(x[2]), math.sin(x[2])
                return [v1 * c - v2 * s, v1 * s + v2 * c, v3 + n3, 0.0, 0.0]

            return dexterous

        def energy_saving(t: float, x: Sequence[float]) -> list[float]:
            dv1, v3 = law.energy_saving(x, reference(t))
            return [x[3] * math.cos(x[2]), x[3] * math.sin(x[2]), v3 + n3, dv1 + n1, 0.0]

        return energy_saving


LOOPS: dict[str, type[UnifiedLoop] | type[NaiveLoop]] = {"unified": UnifiedLoop, "naive": NaiveLoop}


@dataclass
class SimulationResult:
    """A finished offline run: the trace (rows x TRACE_COLUMNS) and its summary."""

    trace: np.ndarray
    summary: dict[str, Any]
    events: list[SwitchEvent] = field(default_factory=list)

    def column(self, name: str) -> np.ndarray:
        return self.trace[:, TRACE_COLUMNS.index(name)]

    def write_trace_and_figure(self, directory: RunDirectory, title: str) -> None:
        """trace.csv and figure.png into the run's directory, as every offline run writes them
        (the ``simulate`` command and a campaign's runs); a trace not written is an OutputError."""
        from mecanum_hil.deploy.record.figures import save_paper_figure
        from mecanum_hil.deploy.record.outputs import FIGURE, OutputError

        writer = directory.trace_writer(TRACE_COLUMNS)
        try:
            writer.write_all(self.trace)
        finally:
            writer.close()
        if writer.error is not None:
            raise OutputError(f"cannot write {writer.error}")
        save_paper_figure(TRACE_COLUMNS, self.trace, directory.file(FIGURE), title)


class Integration(NamedTuple):
    """The closed loop's trace (rows x TRACE_COLUMNS), its switch events, and why it ended early."""

    trace: np.ndarray
    events: list[SwitchEvent]
    stop_reason: str | None


def integrate(
    scenario: config.Scenario,
    controller: str = "unified",
    noise: bool = True,
    hold_sigma: int | None = None,
    progress: Callable[[float], None] | None = None,
    model: ModelForm | None = None,
) -> Integration:
    """Run the closed loop; ``hold_sigma`` overrides the schedule with a constant request.

    ``model`` replaces the closed-form Mecanum model, as plant and in the law (unified only).
    """
    reference = Reference(scenario.trajectory)
    schedule = SigmaSchedule(scenario.sigma)
    loop: ClosedLoop = LOOPS[controller](scenario, reference, model)
    period = scenario.period
    steps = round(scenario.duration / period)
    noise_source = None
    if noise and scenario.noise is not None and scenario.noise.q > 0:
        spec = scenario.noise
        noise_source = noise_process(spec.model, spec.q, spec.k, spec.step, spec.seed)
    geometry = scenario.robot.geometry
    x = list(scenario.initial_state.as_tuple())
    rows = np.empty((steps + 1, len(TRACE_COLUMNS)))
    zero = np.zeros(3)
    recorded = 0
    stop_reason = None
    for k in range(steps + 1):
        t = k * period
        try:
            sample = reference(t)
            requested = schedule(t) if hold_sigma is None else hold_sigma
            decision = loop.decide(t, x, requested, sample)
            x = loop.prepare(t, x, decision, sample)
            u = loop.inputs(x, decision, sample)
            n = zero if noise_source is None else noise_source.advance_to(t)
            theta_ref = decision.orientation(sample)[0]
            wheels = inverse(geometry, x[3], x[4], u[2] + n[2])
            rows[k] = (
                t, requested, decision.sigma, sample.x[0], sample.y[0], sample.theta[0], theta_ref,
                *x, u[0] + n[0], u[1] + n[1], u[2] + n[2], *wheels, *n,
            )  # fmt: skip
            recorded = k + 1
            if k == steps:
                break
            solution = solve_ivp(
                loop.rhs(decision, n), (t, t + period), x, method="DOP853", rtol=RTOL, atol=ATOL
            )
        except SingularityError as exc:
            # A controller that meets its singularity (the naive baseline can) ends the run.
            stop_reason = f"{exc} (t = {t:.2f} s)"
            break
        if not solution.success:
            raise RuntimeError(f"integration failed at t = {t:.3f} s: {solution.message}")
        x = solution.y[:, -1].tolist()
        if progress is not None:
            progress(t + period)
    return Integration(rows[:recorded], list(loop.events), stop_reason)


def simulate(
    scenario: config.Scenario,
    controller: str = "unified",
    noise: bool = True,
    progress: Callable[[float], None] | None = None,
) -> SimulationResult:
    """The scenario, and the same scenario held in dexterous mode for the energy comparison."""
    trace, events, stop_reason = integrate(scenario, controller, noise, progress=progress)
    held = integrate(scenario, controller, noise, hold_sigma=1)
    summary = summarize(scenario, trace, events, held.trace if held.stop_reason is None else None)
    summary["controller"] = controller
    summary["noise"] = bool(noise and scenario.noise is not None)
    summary["stop_reason"] = stop_reason
    summary.setdefault("energy_dexterous_only", None)
    return SimulationResult(trace, summary, events)
