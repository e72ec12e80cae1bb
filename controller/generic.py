"""Symbolic systems of the paper's form (eq. Sigma12) -> relative degrees, A, A_bar, b, compiled.

Given f(x), G(x) and the outputs y1 = h1(x1), y2 = h2(x1), y3 = h3(x2) as sympy expressions, the
derivation computes the Lie derivatives, finds the vector relative degrees r of (u, y) and r_bar of
(u, y_bar) at a point x0, checks Assumptions 1 and 2, and compiles (with common-subexpression
elimination) the numeric functions the unified law needs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import sympy as sp

from mecanum_hil.controller.form import SINGULAR_DET, check_sigma
from mecanum_hil.mecanum.errors import ModelError, SingularityError

_SYMBOLIC_INVERSE_MAX_INPUTS = 4


@dataclass
class SymbolicSystem:
    """x' = f(x) + G(x) u with outputs y1 = h1(x1), y2 = h2(x1), y3 = h3(x2) (eq. Sigma12)."""

    name: str
    x1: Sequence[sp.Symbol]
    x2: Sequence[sp.Symbol]
    u: Sequence[sp.Symbol]
    f: sp.Matrix
    G: sp.Matrix
    h1: Sequence[sp.Expr]
    h2: Sequence[sp.Expr]
    h3: Sequence[sp.Expr]
    output_names: Sequence[str]
    params: Mapping[sp.Symbol, float] = field(default_factory=dict)
    wrapped_y2: Sequence[bool] = ()

    @property
    def states(self) -> list[sp.Symbol]:
        return [*self.x1, *self.x2]


@dataclass
class OutputChain:
    """One output's Lie derivatives: [h, L_f h, ..., L_f^(r-1) h], A row, b = L_f^r h."""

    name: str
    derivatives: list[sp.Expr]
    row: list[sp.Expr]
    drift: sp.Expr

    @property
    def degree(self) -> int:
        return len(self.derivatives)


@dataclass
class Derivation:
    """The result of :func:`derive`: chains of y1, y2, y3 and the matrices of Lemma 1."""

    system: SymbolicSystem
    y1: list[OutputChain]
    y2: list[OutputChain]
    y3: list[OutputChain]

    def matrix(self, sigma: int) -> sp.Matrix:
        """A_sigma for sigma in {0, 1}: A (sigma = 1) or A_bar (sigma = 0), eq. (Atilde)."""
        lower = self.y2 if sigma else self.y3
        return sp.Matrix([c.row for c in [*self.y1, *lower]])

    def drift(self, sigma: int) -> sp.Matrix:
        lower = self.y2 if sigma else self.y3
        return sp.Matrix([c.drift for c in [*self.y1, *lower]])

    @property
    def relative_degree(self) -> tuple[int, ...]:
        """r of (u, y)."""
        return tuple(c.degree for c in [*self.y1, *self.y2])

    @property
    def relative_degree_bar(self) -> tuple[int, ...]:
        """r_bar of (u, y_bar)."""
        return tuple(c.degree for c in [*self.y1, *self.y3])


def lie(h: sp.Expr, vector_field: sp.Matrix, states: Sequence[sp.Symbol]) -> sp.Expr:
    """L_X h = dh/dx . X."""
    return sp.expand(sum(sp.diff(h, s) * vector_field[i] for i, s in enumerate(states)))


def _chain(
    system: SymbolicSystem, h: sp.Expr, name: str, point: Mapping[sp.Symbol, float]
) -> OutputChain:
    states = system.states
    n, p = len(states), len(system.u)
    derivatives = [sp.simplify(h)]
    for k in range(1, n + 1):
        row = [sp.simplify(lie(derivatives[-1], system.G[:, j], states)) for j in range(p)]
        if any(entry != 0 for entry in row):
            if all(sp.N(entry.subs(point)) == 0 for entry in row):
                raise ModelError(
                    f"{system.name}: output {name} has no relative degree at x0: "
                    f"L_g L_f^{k - 1} h is not identically zero but vanishes at x0"
                )
            drift = sp.simplify(lie(derivatives[-1], system.f, states))
            return OutputChain(name, derivatives, row, drift)
        derivatives.append(sp.simplify(lie(derivatives[-1], system.f, states)))
    raise ModelError(
        f"{system.name}: output {name} has no relative degree: L_g L_f^k h = 0 for all k < n"
    )


def _check_structure(system: SymbolicSystem) -> None:
    p, p1, p2, p3 = len(system.u), len(system.h1), len(system.h2), len(system.h3)
    n = len(system.states)
    if system.f.shape != (n, 1) or system.G.shape != (n, p):
        raise ModelError(f"{system.name}: f must be {n}x1 and G {n}x{p}")
    if p1 + p2 != p or p3 != p2:
        raise ModelError(
            f"{system.name}: the form needs p1 + p2 = p and p3 = p2, got p1={p1}, p2={p2}, "
            f"p3={p3}, p={p}"
        )
    if len(system.output_names) != p1 + p2 + p3:
        raise ModelError(f"{system.name}: one name per output is needed")
    params = set(system.params)
    for group, allowed, label in (
        (system.h1, set(system.x1), "y1 = h1(x1)"),
        (system.h2, set(system.x1), "y2 = h2(x1)"),
        (system.h3, set(system.x2), "y3 = h3(x2)"),
    ):
        for h in group:
            stray = h.free_symbols - allowed - params
            if stray:
                names = ", ".join(sorted(str(s) for s in stray))
                raise ModelError(f"{system.name}: {label} must not depend on {names}")


def derive(system: SymbolicSystem, point: Mapping[sp.Symbol, float]) -> Derivation:
    """Relative degrees at ``point`` and the checks of Assumptions 1 and 2."""
    _check_structure(system)
    at = {**system.params, **point}
    missing = [s for s in system.states if s not in at]
    if missing:
        raise ModelError(f"{system.name}: x0 lacks {', '.join(map(str, missing))}")
    names = list(system.output_names)
    p1, p2 = len(system.h1), len(system.h2)
    chains = [
        _chain(system, h, names[i], at) for i, h in enumerate([*system.h1, *system.h2, *system.h3])
    ]
    derivation = Derivation(system, chains[:p1], chains[p1 : p1 + p2], chains[p1 + p2 :])
    n = len(system.states)
    x0 = ", ".join(f"{s}={at[s]:g}" for s in system.states)
    for sigma, label in ((1, "A(x) of (u, y)"), (0, "A_bar(x) of (u, y_bar)")):
        det = sp.N(derivation.matrix(sigma).subs(at).det())
        if abs(complex(det)) < SINGULAR_DET:
            raise ModelError(f"{system.name}: Assumption 1 fails: {label} is singular at x0 ({x0})")
    for degrees, label in (
        (derivation.relative_degree, "r of (u, y)"),
        (derivation.relative_degree_bar, "r_bar of (u, y_bar)"),
    ):
        if sum(degrees) != n:
            raise ModelError(
                f"{system.name}: Assumption 2 fails: the relative degrees {label} are "
                f"{set_text(degrees)} and sum to {sum(degrees)}, but the state dimension n is {n}"
            )
    return derivation


def set_text(degrees: Sequence[int]) -> str:
    return "{" + ", ".join(map(str, degrees)) + "}"


class CompiledSystem:
    """A :class:`Derivation` compiled to plain-float functions (implements ``ModelForm``)."""

    def __init__(self, derivation: Derivation) -> None:
        system = derivation.system
        self.name = system.name
        self.derivation = derivation
        self.state_names = tuple(str(s) for s in system.states)
        self.input_names = tuple(str(s) for s in system.u)
        self.output_names = tuple(system.output_names)
        self.rho1 = tuple(c.degree for c in derivation.y1)
        self.rho2 = tuple(c.degree for c in derivation.y2)
        self.rho3 = tuple(c.degree for c in derivation.y3)
        self.wrapped_y2 = tuple(system.wrapped_y2) or (False,) * len(self.rho2)
        self.params = dict(system.params)
        x = list(system.states)
        param_syms = list(system.params)
        self._param_values = [float(system.params[s]) for s in param_syms]
        args = [x, param_syms]

        def compile_(exprs: Sequence[sp.Expr], extra: Sequence[Any] = ()) -> Any:
            return sp.lambdify([*args, *extra], list(exprs), modules="math", cse=True)

        chains = [*derivation.y1, *derivation.y2, *derivation.y3]
        self._outputs = compile_([d for c in chains for d in c.derivatives])
        self._dynamics = compile_(list(system.f + system.G * sp.Matrix(system.u)), [list(system.u)])
        p = len(system.u)
        v = sp.symbols(f"w0:{p}", cls=sp.Dummy)  # Dummy: no clash with state names
        self._matrices = {s: compile_(list(derivation.matrix(s))) for s in (0, 1)}
        self._drifts = {s: compile_(list(derivation.drift(s))) for s in (0, 1)}
        self._symbolic_inverse = p <= _SYMBOLIC_INVERSE_MAX_INPUTS
        self._inverses = {}
        if self._symbolic_inverse:
            for s in (0, 1):
                matrix = derivation.matrix(s)
                rhs = sp.Matrix(v) - derivation.drift(s)
                det = sp.simplify(matrix.det())
                u = matrix.adjugate().applyfunc(sp.simplify) * rhs
                self._inverses[s] = compile_([det, *u], [list(v)])

    def output_derivatives(self, x: Sequence[float]) -> list[float]:
        return self._outputs(x, self._param_values)  # type: ignore[no-any-return]

    def decoupling(self, x: Sequence[float], sigma: int) -> np.ndarray:
        p = len(self.input_names)
        entries = self._matrices[check_sigma(sigma)](x, self._param_values)
        return np.array(entries, dtype=float).reshape(p, p)

    def drift(self, x: Sequence[float], sigma: int) -> np.ndarray:
        return np.array(self._drifts[check_sigma(sigma)](x, self._param_values), dtype=float)

    def invert(self, x: Sequence[float], sigma: int, v: Sequence[float]) -> list[float]:
        sigma = check_sigma(sigma)
        if not self._symbolic_inverse:
            matrix = self.decoupling(x, sigma)
            if abs(np.linalg.det(matrix)) < SINGULAR_DET:
                raise SingularityError(f"{self.name}: A_sigma is singular (sigma={sigma})")
            rhs = np.asarray(v, dtype=float) - self.drift(x, sigma)
            return [float(value) for value in np.linalg.solve(matrix, rhs)]
        det, *adj_rhs = self._inverses[sigma](x, self._param_values, v)
        if abs(det) < SINGULAR_DET:
            raise SingularityError(
                f"{self.name}: A_sigma is singular (sigma={sigma}, det={det:.3g})"
            )
        return [value / det for value in adj_rhs]

    def dynamics(
        self, t: float, x: Sequence[float], u: Sequence[float], params: object = None
    ) -> list[float]:
        return self._dynamics(x, self._param_values, u)  # type: ignore[no-any-return]


def compile_system(system: SymbolicSystem, point: Mapping[sp.Symbol, float]) -> CompiledSystem:
    """derive() then compile: the generic path from equations to a fast numeric model."""
    return CompiledSystem(derive(system, point))
