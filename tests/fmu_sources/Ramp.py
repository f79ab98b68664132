"""Test FMU: y = offset + slope * t (output at the end of each step); no inputs.

Also exposes an Integer output ``steps`` (number of doStep calls) for recording tests.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


class Ramp(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.slope = 1.0
        self.offset = 0.0
        self.y = 0.0
        self.steps = 0
        self.register_variable(Real("slope", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("offset", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(Integer("steps", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))
        self._t0 = 0.0

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t0 = start_time

    def exit_initialization_mode(self):
        self.y = self.offset + self.slope * self._t0

    def do_step(self, current_time, step_size):
        self.y = self.offset + self.slope * (current_time + step_size)
        self.steps += 1
        return True
