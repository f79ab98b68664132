"""Test FMU: y = u1 + u2, direct feedthrough from both inputs."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class Sum(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u1 = 0.0
        self.u2 = 0.0
        self.register_variable(Real("u1", causality=Fmi2Causality.input))
        self.register_variable(Real("u2", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    getter=lambda: self.u1 + self.u2))

    def do_step(self, current_time, step_size):
        return True
