"""Test FMU: x' = -a x + b u, integrated exactly over each step with u held.

The input set before doStep is held over the step, so the only error of a
co-simulation of several Lags is the coupling error. Output x has no direct
feedthrough.
"""
import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Lag(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.a = 1.0
        self.b = 1.0
        self.x0 = 0.0
        self.u = 0.0
        self.x = 0.0
        for name in ("a", "b", "x0"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("x", causality=Fmi2Causality.output))

    def exit_initialization_mode(self):
        self.x = self.x0

    def do_step(self, current_time, step_size):
        a, h = self.a, step_size
        if a == 0.0:
            self.x += h * self.b * self.u
        else:
            e = math.exp(-a * h)
            self.x = e * self.x + (1.0 - e) * self.b * self.u / a
        return True
