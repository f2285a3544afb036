"""pythonfmu slave Duffing: the plant base of fmu_common/plant.py around hosmc.duffing_fmu.dynamics."""

from pythonfmu import DefaultExperiment

from ..fmu_common.plant import PlantSlave
from .dynamics import rk4_advance
from .parameters import PARAMETERS, PHYSICAL


class Duffing(PlantSlave):
    """Duffing oscillator with hardening spring and friction: hosmc's second shipped plant."""

    author = "hosmc developers"
    description = ("Duffing oscillator m x'' = F + F_d - c x' - k x - k3 x^3 - F_c tanh(x'/v_s) (RK4): a SISO "
                   "plant of relative degree two for the controller's generic model")
    version = "0.1.0"
    PARAMETERS = PARAMETERS
    INPUTS = [("F", "N", "Control force"), ("F_d", "N", "Disturbance force")]
    OUTPUTS = [("x", "m", 0, "Position"), ("v", "m/s", 1, "Velocity dx/dt")]
    STATE_SIZE = 2
    FALLEN_DESCRIPTION = "True when the position magnitude exceeds position_limit_m"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.001)

    def _physics(self, params):
        return {name: float(params[name]) for name in PHYSICAL}

    def _advance(self, t, state, inputs, model, h, max_step):
        return rk4_advance(state[0], state[1], inputs[0] + inputs[1], model, h, max_step)

    def _initial_state(self, p):
        return (p["x_0_m"], p["v_0_m_s"])

    def _is_fallen(self, state, params):
        return abs(state[0]) > params["position_limit_m"]
