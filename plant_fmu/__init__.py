"""hosmc plant: the cart-pole physics (plain functions) and its pythonfmu slave."""
from .dynamics import CartPoleParams, disturbance_torque_N_m, dynamics, energy, rk4_advance

__all__ = ["CartPoleParams", "disturbance_torque_N_m", "dynamics", "energy", "rk4_advance"]
