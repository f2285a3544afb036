"""hosmc's second plant: a Duffing oscillator with friction (plain functions) and its pythonfmu slave."""
from .dynamics import acceleration, rk4_advance

__all__ = ["acceleration", "rk4_advance"]
