"""Test FMU: y = u (feedthrough); doStep returns fmi2Discard once t > t_fail."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class FailAfter(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.t_fail = 0.5
        self.u = 0.0
        self.register_variable(Real("t_fail", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output, getter=lambda: self.u))

    def do_step(self, current_time, step_size):
        if current_time > self.t_fail:
            self.log(f"deliberate failure at t={current_time:.6g}", status=Fmi2Status.error)
            return False
        return True
