"""pythonfmu slave CartPole: the plant base of fmu_common/plant.py around hosmc.plant_fmu.dynamics.

Inputs are held over each communication step, which is split into equal RK4 substeps no longer than
max_internal_step_s, so any (variable) communication step works.
"""

from pythonfmu import DefaultExperiment

from ..fmu_common.plant import PlantSlave
from .dynamics import CartPoleParams, rk4_advance
from .parameters import PARAMETERS, PHYSICAL


class CartPole(PlantSlave):
    """Cart-pole with severe model uncertainty against the controllers' nominal model, and disturbance inputs."""

    author = "hosmc developers"
    description = ("Inverted pendulum on a cart (4 states, RK4), true-plant parameters of the hosmc benchmark; "
                   "the cart is not controlled and drifts")
    version = "0.1.0"
    PARAMETERS = PARAMETERS
    INPUTS = [("F", "N", "Control force on the cart"), ("tau_d", "N.m", "Disturbance torque at the pivot"),
              ("F_d", "N", "Disturbance force on the cart")]
    OUTPUTS = [("x_cart", "m", 0, "Cart position"), ("v_cart", "m/s", 1, "Cart velocity"),
               ("theta", "rad", 2, "Pole angle, 0 = upright, > 0 leaning towards -x"),
               ("omega", "rad/s", 3, "Pole angular rate d theta/dt")]
    STATE_SIZE = 4
    FALLEN_DESCRIPTION = "True when the angle magnitude exceeds fall_limit_rad"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.001)

    def _physics(self, params):
        return CartPoleParams(**{name: params[name] for name in PHYSICAL})

    def _advance(self, t, state, inputs, model, h, max_step):
        return rk4_advance(t, state, inputs, model, h, max_step)

    def _initial_state(self, p):
        return (p["x_0_m"], p["v_0_m_s"], p["theta_0_rad"], p["omega_0_rad_s"])

    def _is_fallen(self, state, params):
        return abs(state[2]) > params["fall_limit_rad"]
