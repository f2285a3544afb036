"""The Python API: `import hosmc`, then `hosmc.simulate(...)`, `hosmc.metrics(...)`, `hosmc.build(...)`,
`hosmc.load_scenario(...)`. It is the command line's own code path, so a frame from `simulate` equals the
`result.csv` of `hosmc run` on the same scenario."""
from __future__ import annotations

import hashlib
import math
import os
import sys
from collections.abc import Iterable, Mapping
from dataclasses import replace
from pathlib import Path

import pandas as pd

from hosmc.config.scenario import Scenario, did_you_mean, load_scenario, with_parameter
from hosmc.errors import ScenarioError
from hosmc.master.execution import whole_steps


def default_fmu_dir() -> Path:
    """Where the built-in FMUs are built and kept: $HOSMC_FMU_DIR, else a folder of the user's cache for this
    interpreter (an FMU records the interpreter that built it, so two venvs must not rebuild over each other)."""
    if os.environ.get("HOSMC_FMU_DIR"):
        return Path(os.environ["HOSMC_FMU_DIR"])
    interpreter = hashlib.sha256(os.path.realpath(sys.executable).encode()).hexdigest()[:8]  # python = python3.11
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "hosmc" / "fmus" / \
        f"{sys.implementation.cache_tag}-{interpreter}"


API_NAMES = {"parameters": "parameters[{}]", "stop_time": "stop_time", "step_size": "step_size",
             "record": "record"}  # how a refusal names an argument of simulate/run


def with_changes(scenario: Scenario, parameters: Mapping[str, float] | None = None, stop_time: float | None = None,
                 step_size: float | None = None, record: Iterable[str] | None = None,
                 names: Mapping[str, str] = API_NAMES, where: str = "(hosmc API)") -> Scenario:
    """The scenario with parameters ("instance.parameter": value), stop time, step size or recorded columns
    replaced. A refusal names the change where it was made (`where`: "(command line)", and the option in
    `names`), also when it is found later against the FMUs (Scenario.origins)."""
    fmus = {f.name: f for f in scenario.fmus}
    origins = dict(scenario.origins)
    for qualified, value in (parameters or {}).items():
        inst, _, name = qualified.partition(".")
        option = names["parameters"].format(qualified)
        if inst not in fmus or not name:
            raise ScenarioError(where, option, f"names no parameter of an instance (have {', '.join(fmus)}"
                                f"{did_you_mean(inst, fmus, ' as the instance')}): use instance.parameter")
        fmus[inst] = with_parameter(fmus[inst], name, value)
        origins[f"system.fmus.{inst}.parameters.{name}"] = (where, option)
    run = _changed_run(scenario, stop_time, step_size, names, where)
    if record is not None:
        run = replace(run, record=tuple(record))
        origins.update({f"run.record[{i}]": (where, names["record"]) for i in range(len(run.record))})
    return replace(scenario, fmus=tuple(fmus[f.name] for f in scenario.fmus), run=run, origins=origins)


def _changed_run(scenario: Scenario, stop_time, step_size, names: Mapping[str, str], where: str):
    """The run section with a new stop time or step; a bad one is blamed on the option that gave it."""
    run = scenario.run
    for option, value in (("step_size", step_size), ("stop_time", stop_time)):
        if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ScenarioError(where, names[option], f"must be a finite positive number of seconds, got {value!r}")
    if step_size is not None:
        run = replace(run, step_size_s=float(step_size))
    if stop_time is not None:
        run = replace(run, horizon_s=float(stop_time) - run.start_time_s)
    if not run.horizon_s > 0 or whole_steps(run.horizon_s, run.step_size_s) is None:
        changed = [names[o] for o, v in (("stop_time", stop_time), ("step_size", step_size)) if v is not None]
        file, key = (where, " and ".join(changed)) if changed else (scenario.path, "run.horizon_s")
        raise ScenarioError(file, key, f"the horizon {run.horizon_s!r} s is not a positive whole number of steps "
                                       f"of {run.step_size_s!r} s (at most 10^12 steps)")
    return run


def simulate(scenario: str | Path | Scenario, parameters: Mapping[str, float] | None = None,
             stop_time: float | None = None, step_size: float | None = None, record: Iterable[str] | None = None,
             fmu_dir: str | Path | None = None) -> pd.DataFrame:
    """Run a scenario (a built-in name such as "T1_arbfnn", a .toml path, or a Scenario) in the fmpy master
    and return its rows. A run that stops early raises its SimulationError, with the rows recorded until
    then as its `frame`."""
    from hosmc.results import metrics_columns
    from hosmc.runner import run_scenario

    base = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    scenario_run = with_changes(base, parameters, stop_time, step_size, record)
    result = run_scenario(scenario_run, Path(fmu_dir) if fmu_dir is not None else default_fmu_dir())
    result.frame.attrs["metrics_columns"] = metrics_columns(scenario_run.metrics)
    if not result.completed:
        result.failure.frame = result.frame
        raise result.failure
    return result.frame


def run(scenario: str | Path | Scenario, out: str | Path, parameters: Mapping[str, float] | None = None,
        stop_time: float | None = None, step_size: float | None = None, record: Iterable[str] | None = None,
        fmu_dir: str | Path | None = None) -> dict:
    """Run a scenario into the folder `out` exactly as `hosmc run` does (result.csv and metrics.json, streamed
    to disk and committed together) and return the summary metrics.json holds. A run that stops midway is
    written too: the summary says `completed: false` and why."""
    from hosmc.results import write_run
    from hosmc.runner import prepare_run

    base = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    prepared = prepare_run(with_changes(base, parameters, stop_time, step_size, record),
                           Path(fmu_dir) if fmu_dir is not None else default_fmu_dir())
    return write_run(prepared, folder).summary


def metrics(frame: pd.DataFrame, scenario: str | Path | Scenario | None = None, output: str | None = None,
            control: str | None = None, settle_band: float | None = None) -> dict[str, float]:
    """IAE, ITAE, ISE, chattering measures, overshoot and settling time of a frame (docs/guide.md, "Results
    and metrics"). The columns are the scenario's ([metrics], else what feeds its controller): from
    `scenario`, else from the frame itself when `simulate` made it; `output`, `control`, `settle_band` override
    them. No plant's column is assumed: without any of these it is a ValueError saying what to give."""
    from hosmc.results import metrics_columns, scoring_columns
    from hosmc.studies.metrics import compute_metrics

    known = frame.attrs.get("metrics_columns")
    if scenario is not None:
        known = metrics_columns((scenario if isinstance(scenario, Scenario) else load_scenario(scenario)).metrics)
    chosen = scoring_columns(known, output, control, settle_band)
    if chosen is None:
        raise ValueError("hosmc.metrics: which columns? Give scenario= (its [metrics] or its connections say), or "
                         "output= and control= (the frame has " + ", ".join(frame.columns) + ")")
    return compute_metrics(frame, **chosen)


def build(out_dir: str | Path | None = None, n: int = 2, fmi: int = 2) -> tuple[Path, Path]:
    """The controller FMU for system order n and the plant FMU in out_dir (default: the API's FMU folder),
    built there unless they are current, as FMI `fmi` (2 or 3) FMUs. The layout is the runner's: n = 2 at the
    top, other n in nN/, FMI 3.0 builds in fmi3/, so one folder holds every order and version."""
    from hosmc.builder.package import CONTROLLER, PLANT_NAME, check_fmi
    from hosmc.runner import builtin_fmu_path

    folder = Path(out_dir) if out_dir is not None else default_fmu_dir()
    fmi = check_fmi(fmi)
    return builtin_fmu_path(folder, CONTROLLER, n, fmi=fmi), builtin_fmu_path(folder, PLANT_NAME, None, fmi=fmi)
