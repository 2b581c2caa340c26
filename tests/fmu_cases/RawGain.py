"""Test FMU for ``fracimp check``: a plain pythonfmu 0.7.0 slave, built with ``pythonfmu build`` and NOT
completed by our build (no units, no InitialUnknowns, no dependencies): the checker must fail it."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class RawGain(Fmi2Slave):
    """y = k u, with nothing of our modelDescription completion."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.k = 2.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))

    def do_step(self, current_time, step_size):
        self.y = self.k * self.u
        return True
