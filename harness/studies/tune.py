"""`hosmc tune`: the controller's gains of a scenario, tuned on the Dask engine the sweeps use.

The optimizer is optuna's TPE sampler (constrained: the chattering budget TV(u)/s <= X is its constraint),
seeded, asked for a fixed batch of trials at a time and told their results in trial order, so the same seed
gives the same trials whatever the number of workers. Trial 0 is always the scenario as it stands (its own
gains); its TV(u)/s is the default budget, so that a tuned result is no rougher than the start.

A trial is one of: ok (within the budget), over_budget, fell (the plant's `fallen` output rose), failed (an
FMU error, a non-finite state, a run that could not start). Only an ok trial can be the best; the others
are told to the optimizer as infeasible, so it learns to avoid them. Every trial is recorded.

Search spaces (log-scaled, each law's `search_space` in its module): the surface by its pole (all n poles
at -p: the one knob a control engineer turns; lambda_i and lambda_I follow), the reaching or super-twisting
gains, the adaptation or observer rates. A range is widened to hold the scenario's own value. `--params`
picks other tunable real parameters too: their range is a decade either side of the scenario's value.
"""
from __future__ import annotations

import math
import sys
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from hosmc.config.catalog import CONTROLLER
from hosmc.config.scenario import Scenario, load_scenario, read_toml, resolve_scenario_path
from hosmc.errors import ScenarioError
from hosmc.fmu_src.laws.base import SURFACE_SPACE
from hosmc.fmu_src.laws.registry import law_class, law_number
from hosmc.fmu_src.parameters import default_values, parameter_specs
from hosmc.progress import bar
from hosmc.results import write_csv_atomically
from hosmc.studies.limits import RUN_TIMEOUT_S
from hosmc.studies.metrics import METRIC_NAMES

OBJECTIVES = ("IAE", "ITAE", "ISE")
INFEASIBLE = 1e12  # the value and constraint violation told for a trial that fell or failed


def law_space(law: int, r: int, values: Mapping[str, float] | None = None) -> dict[str, tuple[float, float]]:
    """The default search space of a law, as its module declares it (laws/base.py `search_space`: parameter:
    (low, high), every one log-scaled); `values` (the controller's parameters) add the knobs of the variants
    that are switched on."""
    return dict(law_class(law).search_space(r, values or {}))


@dataclass(frozen=True)
class TuneSetup:
    scenario: Scenario
    instance: str  # the controller instance whose parameters are tuned
    n: int
    own: dict[str, float]  # the scenario's own value of every tuned parameter
    space: dict[str, tuple[float, float]]


def controller_instance(scenario: Scenario) -> tuple[str, int]:
    """The instance of the hosmc controller in a scenario, and its system order."""
    for spec in scenario.fmus:
        if spec.fmu == CONTROLLER or Path(spec.fmu).name == f"{CONTROLLER}.fmu":
            return spec.name, spec.n or 2
    raise ScenarioError(scenario.path, "system.fmus", f"has no {CONTROLLER} controller to tune")


def equivalent_pole(values: dict, n: int) -> float:
    """The surface pole p whose (s + p)^n has the constant term of the given surface (lambda_I = p^n), or
    from lambda_0 when there is no integral: how trial 0's surface is placed in the pole's search space."""
    if values.get("surface_pole", 0.0) > 0:
        return float(values["surface_pole"])
    if values["lambda_I"] > 0:
        return float(values["lambda_I"]) ** (1.0 / n)
    if n >= 2 and values["lambda_0"] > 0:  # lambda_0 = n p^(n-1)
        return (float(values["lambda_0"]) / n) ** (1.0 / (n - 1))
    return SURFACE_SPACE["surface_pole"][0]


def setup(scenario_path: str | Path, params: list[str] | None = None) -> TuneSetup:
    scenario = load_scenario(scenario_path)
    instance, n = controller_instance(scenario)
    values = {**default_values(n), **scenario.fmu(instance).parameters}
    try:
        law = law_number(int(values["law"]) if isinstance(values["law"], float) else values["law"])
    except ValueError as err:
        raise ScenarioError(scenario.path, f"system.fmus.{instance}.parameters.law", str(err)) from None
    space = law_space(law, int(values["r"]), values)
    specs = {s.name: s for s in parameter_specs(n)}
    if params:
        chosen = {}
        for name in params:
            spec = specs.get(name)
            if spec is None or not spec.tunable or spec.kind != "real":
                raise ScenarioError("(command line)", "--params", f"{name!r} is not a tunable real parameter of "
                                    f"the controller (the law's default space: {', '.join(space)})")
            owner = _other_laws_parameter(law, name, n)
            if owner is not None and name not in space:
                raise ScenarioError("(command line)", "--params", f"{name} is a parameter of the {owner} law, which "
                                    f"this scenario's law ({law_class(law).__name__}) does not use: tuning it would "
                                    f"change nothing (the law's default space: {', '.join(space)})")
            if name in space:
                chosen[name] = space[name]
            elif name == "surface_pole" or values[name] > 0:
                v = equivalent_pole(values, n) if name == "surface_pole" else float(values[name])
                chosen[name] = (v / 10.0, v * 10.0)
            else:
                raise ScenarioError("(command line)", "--params", f"{name} is {values[name]!r} in the scenario: "
                                    "a log-scaled range needs a positive value to centre on")
        space = chosen
    own = {name: equivalent_pole(values, n) if name == "surface_pole" else float(values[name]) for name in space}
    space = {name: (min(lo, own[name]) if own[name] > 0 else lo, max(hi, own[name])) for name, (lo, hi) in
             space.items()}
    return TuneSetup(scenario, instance, n, own, space)


def _other_laws_parameter(law: int, name: str, n: int) -> str | None:
    """The law that declares `name` when it is another law's own parameter, not the base table's nor `law`'s."""
    from hosmc.fmu_src.laws.registry import LAWS

    if any(spec.name == name for spec in law_class(law).own_parameters(n)):
        return None
    return next((other.name for other in LAWS if other.number != law
                 and any(spec.name == name for spec in law_class(other.number).own_parameters(n))), None)


def _status(row: dict, objective: str, budget: float) -> str:
    if row.get("status") != "ok":
        return "failed"
    if row.get("fell"):
        return "fell"
    if not math.isfinite(row.get(objective, math.nan)):
        return "failed"
    return "over_budget" if row["tv_u_per_s"] > budget else "ok"


def _study(seed: int, trials: int):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True,
                                         n_startup_trials=min(10, max(2, trials // 4)))
    return optuna.create_study(direction="minimize", sampler=sampler)


def tune(scenario_path: str | Path, out_dir: Path, fmu_dir: Path, trials: int = 40, budget_tv: float | None = None,
         objective: str = "IAE", params: list[str] | None = None, workers: int = 2, scheduler: str | None = None,
         seed: int = 0, batch: int = 8, progress: bool = False, plots: bool = True, client=None,
         resume: bool = False, overwrite: bool = False, run_timeout_s: float | None = None) -> pd.DataFrame:
    """Tune; writes out_dir/trials.csv, best.toml, convergence.png, response.png; returns the trials (their
    `attrs["space"]`: the tuned parameters and ranges). A Dask `client` (cluster.dask_client) is used instead of
    a cluster of its own. Every finished trial is in out_dir/trials.jsonl; `resume` continues from it: the
    sampler, seeded and told the same results in the same order, asks the same trials again, and those the
    journal holds are told from it, not run (a journal recorded with other settings is refused)."""
    import contextlib

    import optuna

    from hosmc.studies.cluster import dask_client
    from hosmc.studies.journal import Journal
    from hosmc.studies.sweep import run_settings

    if objective not in OBJECTIVES:
        raise ScenarioError("(command line)", "--objective", f"must be one of {', '.join(OBJECTIVES)}")
    if trials < 1 or batch < 1:
        raise ScenarioError("(command line)", "--trials" if trials < 1 else "--batch", "must be at least 1")
    if budget_tv is not None and not (budget_tv > 0 and math.isfinite(budget_tv)):
        raise ScenarioError("(command line)", "--budget-tv", f"must be a positive number, got {budget_tv!r}")
    path = resolve_scenario_path(scenario_path)
    plan = setup(path, params)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    study = _study(seed, trials)
    distributions = {name: optuna.distributions.FloatDistribution(lo, hi, log=True)
                     for name, (lo, hi) in plan.space.items()}
    journal = Journal(out_dir / "trials.jsonl", resume=resume, overwrite=overwrite)
    if resume and journal.done:  # once, not once per batch (a resumed compare has hundreds of batches)
        sys.stderr.write(f"resuming: {len(journal.done)} of {trials} trials recorded in {journal.path}, "
                         f"{max(trials - len(journal.done), 0)} to run\n")
    rows: list[dict] = []
    budget = budget_tv
    start = time.perf_counter()

    def settings(number: int, values: dict | None) -> dict:
        gains = {f"{plan.instance}.{k}": v for k, v in (values or {}).items()}
        return {"run": number, "sample": 0, "seed": seed, "scenario": str(path), **gains}

    def record(trial, row: dict, values: dict) -> None:
        nonlocal budget
        if budget is None:  # trial 0 sets the default budget: no rougher than the start
            if row.get("status") != "ok" or row.get("fell") or not math.isfinite(row.get("tv_u_per_s", math.nan)):
                why = "fell" if row.get("fell") else (row.get("error") or "failed")
                raise ScenarioError("(command line)", "--budget-tv", f"trial 0, the scenario's own gains, {why}: it "
                                    "gives no chattering budget to keep (an infinite one would let any trial win): "
                                    "give --budget-tv X, or start from gains that run")
            budget = row["tv_u_per_s"]
        status = _status(row, objective, budget)
        value = row[objective] if status in ("ok", "over_budget") else INFEASIBLE
        violation = row["tv_u_per_s"] - budget if status in ("ok", "over_budget") else INFEASIBLE
        trial.set_constraint("tv_u_per_s", min(violation, INFEASIBLE) if math.isfinite(violation) else -1.0)
        study.tell(trial, value)
        rows.append({"trial": row["run"], "status": status, "objective": row.get(objective, math.nan),
                     **{k: values[k] for k in plan.space},
                     **{m: row.get(m, math.nan) for m in METRIC_NAMES}, "fell": bool(row.get("fell", False)),
                     "error": row.get("error", ""), "wall_time_s": row.get("wall_time_s", math.nan)})

    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(dask_client(workers, scheduler))
        shown = stack.enter_context(bar(trials, f"tune {objective}", progress, unit="trial"))
        # trial 0 told as the scenario's own values; one the log-scaled range cannot hold (a gain of 0, as T3's
        # k_1) as the range's low end, the nearest it has (the run itself is the scenario, unchanged)
        study.enqueue_trial({k: v if v > 0 else plan.space[k][0] for k, v in plan.own.items()})
        number = 0
        while number < trials:
            size = 1 if number == 0 else min(batch, trials - number)
            asked = [study.ask(distributions) for _ in range(size)]
            runs = [settings(number + i, None if number + i == 0 else t.params) for i, t in enumerate(asked)]
            frame = run_settings(runs, path.parent, fmu_dir, journal=journal, client=client, shown=shown,
                                 progress=False, resume=resume, run_timeout_s=run_timeout_s or RUN_TIMEOUT_S,
                                 say_resume=False)
            for trial, row in zip(asked, frame.to_dict("records")):
                record(trial, row, plan.own if row["run"] == 0 else trial.params)
            number += size
            write_csv_atomically(pd.DataFrame(rows), out_dir / "trials.csv")  # an interrupted tune keeps these
            best = _best(rows)
            if hasattr(shown, "set_postfix"):
                shown.set_postfix({f"best {objective}": f"{best['objective']:.4g}" if best else "-"})
    table = pd.DataFrame(rows)
    table.attrs["space"] = dict(plan.space)  # the tuned parameters and their ranges, for the table's readers
    best = _best(rows)
    wall = time.perf_counter() - start
    write_best(path, out_dir / "best.toml", plan, best, objective, budget, trials, seed, wall, str(scenario_path))
    if plots:
        plot_convergence(table, objective, budget, out_dir / "convergence.png")
        plot_response(path, out_dir / "best.toml", fmu_dir, out_dir / "response.png")
    return table


def _best(rows: list[dict]) -> dict | None:
    """The ok trial with the lowest objective (the earliest of equals), or None."""
    ok = [r for r in rows if r["status"] == "ok"]
    return min(ok, key=lambda r: (r["objective"], r["trial"])) if ok else None


def write_best(source: Path, dest: Path, plan: TuneSetup, best: dict | None, objective: str, budget: float,
               trials: int, seed: int, wall_s: float, named: str | None = None) -> None:
    """The input scenario with the best trial's gains written in; file paths made relative to dest."""
    import os

    from hosmc.config.catalog import BUILTIN_FMUS
    from hosmc.config.toml_writer import dumps

    data = read_toml(source)
    base = Path(source).resolve().parent

    def moved(value: str) -> str:
        return os.path.relpath((base / value).resolve(), dest.parent.resolve())

    for inst in data.get("system", {}).get("fmus", {}).values():
        if isinstance(inst.get("fmu"), str) and inst["fmu"] not in BUILTIN_FMUS:
            inst["fmu"] = moved(inst["fmu"])
    events = data.get("events", {})
    for section in [events.get("reference", {}), *events.get("disturbances", [])]:
        if isinstance(section.get("file"), str):
            section["file"] = moved(section["file"])
    if best is not None and best["trial"] != 0:
        gains = data["system"]["fmus"][plan.instance].setdefault("parameters", {})
        gains.update({k: float(best[k]) for k in plan.space})
        summary = (f"tuned by hosmc tune (trial {best['trial']} of {trials}): {objective} {best['objective']:.6g} "
                   f"at TV(u)/s {best['tv_u_per_s']:.4g} <= {budget:.4g}")
    elif best is not None:
        summary = f"hosmc tune found nothing better than the scenario's own gains in {trials} trials"
    else:
        summary = f"hosmc tune found no trial within the budget TV(u)/s <= {budget:.4g}: the gains are unchanged"
    data["description"] = f"{data.get('description', '')} [{summary}]".strip()
    header = (f"Written by `hosmc tune {named or source}` (seed {seed}, {trials} trials, {wall_s:.0f} s): {summary}.\n"
              f"Tuned: {', '.join(plan.space)} of instance {plan.instance}. Run it with `hosmc run {dest.name}`.")
    dest.write_text(dumps(data, header), encoding="utf-8")


def plot_convergence(table: pd.DataFrame, objective: str, budget: float, path: Path) -> None:
    """Each trial's objective (by status) and the best one so far, against the trial number."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(8, 5))
    for status, marker in (("ok", "o"), ("over_budget", "x"), ("fell", "v"), ("failed", "s")):
        part = table[(table["status"] == status) & np.isfinite(table["objective"])]
        if len(part):
            ax.scatter(part["trial"], part["objective"], marker=marker, s=22, alpha=0.7, label=status)
    ok = table["objective"].where(table["status"] == "ok")
    ax.step(table["trial"], ok.cummin().ffill(), where="post", color="black", label="best within the budget")
    ax.set_yscale("log")
    ax.set_xlabel("trial (0 = the scenario's own gains)")
    ax.set_ylabel(objective)
    ax.set_title(f"hosmc tune: {objective}, budget TV(u)/s <= {budget:.4g}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_response(start: Path, tuned: Path, fmu_dir: Path, path: Path) -> None:
    """The tuned run against the starting one: output and reference, control."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hosmc.results import column_units
    from hosmc.runner import REFERENCE_COLUMN, prepare_run, run_prepared
    from hosmc.studies.plots import axis_label, disturbance_instants, mark_instants

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    for label, scenario_path, colour in (("start", start, "tab:grey"), ("tuned", tuned, "tab:blue")):
        scenario = load_scenario(scenario_path)
        prepared = prepare_run(scenario, fmu_dir)
        units = column_units(prepared)
        frame = run_prepared(prepared).frame
        m = scenario.metrics
        top.plot(frame["time"], frame[m.output], color=colour, label=f"{label}: {m.output}")
        bottom.plot(frame["time"], frame[m.control], color=colour, lw=0.8, label=f"{label}: {m.control}")
    if REFERENCE_COLUMN in frame:
        top.plot(frame["time"], frame[REFERENCE_COLUMN], "--", color="tab:orange", label="reference")
    driven = [target for source, target in scenario.connections if source == m.control]  # a unit-free u
    top.set_ylabel(axis_label(m.output, units.get(m.output, "")))
    bottom.set_ylabel(axis_label(m.control, units.get(m.control) or next((units.get(d, "") for d in driven), "")))
    bottom.set_xlabel("t [s]")
    mark_instants([top, bottom], disturbance_instants(scenario), frame["time"].iloc[0], frame["time"].iloc[-1])
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    top.set_title(f"{scenario.name}: the scenario's own gains against the tuned ones")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
