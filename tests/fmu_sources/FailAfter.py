"""Test FMU: y = u (feedthrough); doStep fails once t > t_fail.

``raise_error = False``: do_step returns False (pythonfmu reports fmi2Discard).
``raise_error = True``: do_step raises (our wrapper reports fmi2Error with the message).
"""
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class FailAfter(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.t_fail = 0.5
        self.u = 0.0
        self.raise_error = False
        self.register_variable(Boolean("raise_error", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed))
        self.register_variable(Real("t_fail", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output, getter=lambda: self.u))

    def do_step(self, current_time, step_size):
        if current_time > self.t_fail:
            if self.raise_error:
                raise RuntimeError(f"deliberate exception at t={current_time:.6g}")
            self.log(f"deliberate failure at t={current_time:.6g}", status=Fmi2Status.error)
            return False
        return True
