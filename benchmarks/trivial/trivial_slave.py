"""A trivial pythonfmu FMU for the benchmarks' floor: out = the input held over the step."""
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class Trivial(Fmi2Slave):
    description = "out = in: the cost of FMI and pythonfmu alone"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u_in, self.out = 0.0, 0.0
        self.register_variable(Real("u_in", causality=Fmi2Causality.input, description="input"))
        self.register_variable(Real("out", causality=Fmi2Causality.output, description="the input"))

    def do_step(self, current_time, step_size):
        self.out = self.u_in
        return True
