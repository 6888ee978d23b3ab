"""The one interface every model offers to transcriptions, simulators and exporters."""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class OdeModel:
    """An explicit ODE ẋ = f(x, u, d, p) with named outputs y = h(x, u, d, p).

    x: states, u: inputs (decision variables of an OCP), d: exogenous signals
    (disturbances, known in advance or estimated), p: numeric parameter vector.
    `state_scale` and `input_scale` are typical magnitudes used to scale NLP variables.
    """

    name: str
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    disturbance_names: tuple[str, ...]
    parameter_names: tuple[str, ...]
    output_names: tuple[str, ...]
    ode: ca.Function  # (x, u, d, p) -> xdot
    outputs: ca.Function  # (x, u, d, p) -> y (column vector, order of output_names)
    state_scale: np.ndarray
    input_scale: np.ndarray
    #: the declarations (name, unit, scale) of states and inputs, and the outputs' units
    states: tuple = ()
    inputs: tuple = ()
    output_units: dict = field(default_factory=dict)

    def state_index(self, name: str) -> int:
        """Row of state `name` in the state vector."""
        try:
            return self.state_names.index(name)
        except ValueError:
            raise KeyError(f"model {self.name!r} has no state {name!r}") from None

    @property
    def nx(self) -> int:
        """Number of states."""
        return len(self.state_names)

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return len(self.input_names)

    @property
    def nd(self) -> int:
        """Number of disturbance inputs."""
        return len(self.disturbance_names)

    @property
    def np(self) -> int:
        """Length of the parameter vector."""
        return len(self.parameter_names)

    def output_index(self, name: str) -> int:
        """Row of output `name` in the output vector."""
        try:
            return self.output_names.index(name)
        except ValueError:
            raise KeyError(f"model {self.name!r} has no output {name!r}") from None

    def output_function(self, names: list[str] | tuple[str, ...]) -> ca.Function:
        """A Function (x, u, d, p) -> the selected outputs, stacked in the given order."""
        x = ca.SX.sym("x", self.nx)
        u = ca.SX.sym("u", self.nu)
        d = ca.SX.sym("d", self.nd)
        p = ca.SX.sym("p", self.np)
        y = self.outputs(x, u, d, p)
        rows = [self.output_index(n) for n in names]
        return ca.Function("selected_outputs", [x, u, d, p], [y[rows]])

    def evaluate_outputs(self, states, inputs, disturbances, params) -> dict[str, np.ndarray]:
        """Outputs along a trajectory: arrays with one column per time point -> dict of rows."""
        n = np.shape(states)[1]
        fmap = self.outputs.map(n)
        p = np.repeat(np.reshape(params, (-1, 1)), n, axis=1)
        y = np.array(fmap(states, inputs, disturbances, p))
        return {name: y[i] for i, name in enumerate(self.output_names)}
