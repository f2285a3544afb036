"""hosmc: the ARBFNN-CROSMC controller as an FMI 2.0 FMU, its cart-pole benchmark, an fmpy master, scenarios,
metrics and the `hosmc` command line.

    import hosmc
    frame = hosmc.simulate("T1_arbfnn", parameters={"controller.k_2": 100.0}, stop_time=5.0)
    print(hosmc.metrics(frame)["IAE"])
"""
__version__ = "0.1.0"
__all__ = ["simulate", "metrics", "build", "load_scenario", "ScenarioError", "SimulationError", "__version__"]

from .errors import ScenarioError, SimulationError


def __getattr__(name: str):
    """The API is imported on first use, so that `import hosmc` (and the command line) stays light."""
    if name in ("simulate", "metrics", "build"):
        from . import api

        return getattr(api, name)
    if name == "load_scenario":
        from .scenario import load_scenario

        return load_scenario
    raise AttributeError(f"module 'hosmc' has no attribute {name!r}")
