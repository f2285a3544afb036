"""hosmc: the ARBFNN-CROSMC controller as an FMI 2.0 and 3.0 co-simulation FMU, its cart-pole benchmark, an fmpy
master, scenarios, metrics and the `hosmc` command line.

    import hosmc
    frame = hosmc.simulate("T1_arbfnn", parameters={"controller.k_2": 100.0}, stop_time=5.0)
    print(hosmc.metrics(frame, scenario="T1_arbfnn")["IAE"])

The package is installed as `hosmc` from the folder harness/ (pyproject.toml maps it); every module imports its
siblings as `hosmc.…`, so the folder imported under another name would be a second, broken copy.
"""
if __name__ != "hosmc":  # `import harness` from the checkout root, or `python -m harness`
    raise ImportError(f"this package is `hosmc`, not `{__name__}`: `pip install -e .` and `import hosmc` "
                      "(or `python -m hosmc`)")

__version__ = "0.1.0"
__all__ = ["simulate", "run", "metrics", "build", "load_scenario", "ScenarioError", "SimulationError",
           "__version__"]

from hosmc.errors import ScenarioError, SimulationError  # noqa: E402 (after the guard)


def __getattr__(name: str):
    """The API is imported on first use, so that `import hosmc` (and the command line) stays light."""
    if name in ("simulate", "run", "metrics", "build"):
        from hosmc import api

        return getattr(api, name)
    if name == "load_scenario":
        from hosmc.config.scenario import load_scenario

        return load_scenario
    raise AttributeError(f"module 'hosmc' has no attribute {name!r}")
