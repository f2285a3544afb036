"""The matched comparison of `hosmc compare`: every law tuned by `hosmc tune` with the same effort, on Table 1
and, where asked (`tasks`), on the tracking task T2, the r = 3 set-point T3 and the Duffing plant,
within the same chattering budget, at two sensor-noise levels, with several independent tuner seeds (one seed
measures the tuner's luck: its spread between seeds exceeded the gap between laws); each seed's winner checked
over 30 s at 1 ms and 2 ms; per law the spread over seeds and, against ESO-STA, a ratio whose bootstrap interval
decides what may be claimed (statistics.py); a Monte Carlo study of the best neuro-adaptive law, ESO-STA and the
paper's law at their median seed's gains.

Why: a hand grid per law decides the winner by where the grid lies (ESO-STA's moved its surface, ARBFNN's
did not). Here every law is searched over the same kinds of knobs (`tune.law_space`: the surface pole, the
reaching or super-twisting gains, the adaptation or observer rates), with the same number of trials and the
same seed, and the budget is the TV(u)/s of the paper's ARBFNN gains at that noise level.

Stable (the `stable_*` columns): the rerun completes, the pole does not fall, and over its last 5 s
max |e| <= STABLE_ERROR_RAD and TV(u)/s <= 2 x the budget (a limit cycle fails one or the other).
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import pandas as pd

from hosmc.config.scenario import BUILTIN_DIR, load_scenario, read_toml
from hosmc.config.toml_writer import dumps
from hosmc.fmu_src.laws.registry import LAWS, law_class
from hosmc.results import write_csv_atomically
from hosmc.studies.compare import NEW_LAWS
from hosmc.studies.limits import RUN_TIMEOUT_S

NOISE_LEVELS_RAD = (0.0, 1e-3)  # std of the noise on theta; omega's is ten times it, in rad/s
RERUNS = {"stable_30s_1ms": (30.0, 0.001), "stable_30s_2ms": (30.0, 0.002)}
STABLE_ERROR_RAD = 0.01
PAPER_LAW = "ARBFNN-CROSMC"
NEURO_ADAPTIVE = ("ARBFNN-CROSMC", "ARBFNN-projection", "ARBFNN-zeta", "ARBFNN-twisting", "ARBFNN-composite",
                  "ARBFNN-ESO", "ARBFNN-nominal", "ARBFNN-composite-nominal", "ARBFNN-ESO-nominal")
TASKS = ("T1", "T2", "T3", "duffing")  # the built-in scenarios <task>_<kind> a search starts from
# name: (the kind of built-in scenario it starts from, parameters set on its controller, parameters to tune or
# None = the law's default space). The starting gains are trial 0 of each search.
def _own(settings: dict) -> dict:
    """compare.py's "controller.X" settings as the controller's own parameters."""
    return {key.split(".", 1)[1]: value for key, value in settings.items()}


CONTENDERS = {
    "PID": ("pid", {}, None),
    "DROSMC": ("drsmc", {}, None),
    "ARBFNN-CROSMC": ("arbfnn", {}, None),
    **{name: ("arbfnn", settings, params) for law in LAWS  # the variants each law's module declares
       for name, (settings, params) in law_class(law.number).matched_variants.items()},
    **{name: ("arbfnn", _own(settings), None) for name, settings in NEW_LAWS.items()},  # STA, QC-HOSM, ESO-STA
}


def base_scenario(name: str, task: str = "T1") -> str | None:
    """The built-in scenario a contender's search on a task starts from; None where there is none (the
    Duffing plant has no PID or DROSMC file: those contenders sit that task out)."""
    base = f"{task}_{CONTENDERS[name][0]}"
    return base if (BUILTIN_DIR / f"{base}.toml").is_file() else None


def checked_choice(tasks: list[str], laws: list[str] | None) -> tuple[tuple[str, ...], list[str] | None]:
    """`--tasks` and `--laws` as the study takes them (ESO-STA, the reference, added to a choice of laws);
    ScenarioError naming the first unknown one and what is known."""
    from hosmc.errors import ScenarioError

    for option, names, known in (("--tasks", tasks, TASKS), ("--laws", laws or [], list(CONTENDERS))):
        unknown = [name for name in names if name not in known]
        if unknown:
            raise ScenarioError("(command line)", option, f"no {unknown[0]!r}; one of {', '.join(known)}")
    if laws is not None and REFERENCE not in laws:
        laws = [*laws, REFERENCE]
    return tuple(dict.fromkeys(tasks)), (list(dict.fromkeys(laws)) if laws is not None else None)


def scenario_file(name: str, level: float, folder: Path, task: str = "T1") -> Path:
    """The contender's scenario of a task at a noise level, written out (the input of its search)."""
    _, settings, _ = CONTENDERS[name]
    data = read_toml(BUILTIN_DIR / f"{base_scenario(name, task)}.toml")
    data["system"]["fmus"]["controller"].setdefault("parameters", {}).update(settings)
    data["name"] = data["label"] = f"{name} on {task} (noise {level:g})"
    if level > 0:
        data.setdefault("events", {})["noise"] = [
            {"target": "controller.x[1]", "std": level, "seed": 1},
            {"target": "controller.x[2]", "std": 10.0 * level, "seed": 2}]
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}_noise{level:g}.toml"
    path.write_text(dumps(data, f"hosmc compare: {name} on {task} with sensor noise {level:g} (x[1]) and "
                                f"{10 * level:g} (x[2]), in the output's units"), encoding="utf-8")
    return path


def _metrics_of(path: Path, fmu_dir: Path) -> dict:
    from hosmc.runner import run_scenario
    from hosmc.studies.metrics import scored

    scenario = load_scenario(path)
    result = run_scenario(scenario, fmu_dir)
    m = scenario.metrics
    return scored(result.frame, m)


def stability(scenario, paths: dict, budget: float) -> dict:
    """Judge a rerun of a scenario (at its own horizon and step) by its last 5 s (in a worker's run process)."""
    from hosmc.runner import run_scenario
    from hosmc.studies.metrics import compute_metrics

    result = run_scenario(scenario, None, paths=paths)
    frame = result.frame
    fallen = [c for c in frame if c.endswith(".fallen")]
    fell = bool(frame[fallen].to_numpy().any()) if fallen else False
    tail = frame["time"] >= frame["time"].iloc[-1] - 5.0
    last = frame[tail]
    m = scenario.metrics
    e = (last[m.output] - (last["reference.y_d"] if "reference.y_d" in last else 0.0)).abs().max()
    # TV(u)/s of the last 5 s: the metrics of the rows from the one before them (whose u they skip)
    before = frame.iloc[max(int(tail.to_numpy().argmax()) - 1, 0):]
    tv = compute_metrics(before, m.output, m.control)["tv_u_per_s"]
    stable = bool(result.completed and not fell and e <= STABLE_ERROR_RAD and tv <= 2.0 * budget)
    return {"stable": stable, "tail_max_abs_e": float(e), "tail_tv_u_per_s": tv, "completed": result.completed}


def matched_comparison(out_dir: Path, fmu_dir: Path, trials: int = 120, workers: int = 2, scheduler: str | None = None,
                       seeds: int = 5, echo=print, progress: bool = False, contenders=None,
                       levels=NOISE_LEVELS_RAD, montecarlo_samples: int = 30, resume: bool = False,
                       overwrite: bool = False, run_timeout_s: float | None = None,
                       tasks: tuple[str, ...] = ("T1",)) -> pd.DataFrame:
    """Tune every contender on every task at every level with the same effort, once per tuner seed 0 .. seeds - 1;
    write matched_seeds.csv (one row per task, law, level and seed: its best trial and the stability of that
    winner), matched.csv (one row per task, law and level: the spread over the seeds, the ratio to ESO-STA with
    its interval, and the verdict; statistics.py), matched.png and, for T1, montecarlo.csv; return the table. With
    `resume`, every search continues from its journal (matched/TASK/noiseL/LAW/seedS/trials.jsonl): none of its
    trials runs twice; a search never started starts. The tables depend on the seeds and trials only, not on the
    workers."""
    from hosmc.studies.cluster import dask_client
    from hosmc.studies.plots import matched_figure
    from hosmc.studies.tune import tune

    out_dir = Path(out_dir)
    names = list(contenders or CONTENDERS)
    rows, curves = [], []
    with dask_client(workers, scheduler) as client:
        for task, level in ((task, level) for task in tasks for level in levels):
            folder = out_dir / "matched" / task / f"noise{level:g}"
            budget = _metrics_of(scenario_file(PAPER_LAW, level, folder / "scenarios", task), fmu_dir)["tv_u_per_s"]
            echo(f"{task}, noise {level:g}: budget TV(u)/s <= {budget:.4g} (the paper's ARBFNN gains); {seeds} seeds "
                 f"of {trials} trials per law")
            for name in names:
                if base_scenario(name, task) is None:
                    echo(f"  {name:>17}: no {task} scenario of its kind, not searched")
                    continue
                path = scenario_file(name, level, folder / "scenarios", task)
                for seed in range(seeds):
                    search = folder / name / f"seed{seed}"
                    start = time.perf_counter()
                    table = tune(path, search, fmu_dir, trials=trials, budget_tv=budget, params=CONTENDERS[name][2],
                                 seed=seed, client=client, progress=progress, plots=False,
                                 resume=resume and (search / "trials.jsonl").is_file(), overwrite=overwrite,
                                 run_timeout_s=run_timeout_s)
                    rows.append({"task": task, **_search_row(name, level, seed, budget, table,
                                                             time.perf_counter() - start)})
                    curves.append(best_so_far(table, name, level, seed).assign(task=task))
                    if rows[-1]["best_trial"] >= 0:
                        for key, check in reruns(search / "best.toml", fmu_dir, budget, client,
                                                 run_timeout_s).items():
                            rows[-1][key] = check["stable"]
                            rows[-1][f"{key}_tail_max_abs_e"] = check["tail_max_abs_e"]
                    else:  # no winner to rerun
                        rows[-1].update({key: None for key in RERUNS})
                echo("  " + law_line(summarize(pd.DataFrame([r for r in rows if r["law"] == name and r["task"] ==
                                                             task and r["noise_std_rad"] == level])).iloc[0]))
        per_seed = pd.DataFrame(rows)
        write_csv_atomically(per_seed, out_dir / "matched_seeds.csv")
        write_csv_atomically(convergence(pd.concat(curves, ignore_index=True)), out_dir / "matched_convergence.csv")
        table = summarize(per_seed)
        write_csv_atomically(table, out_dir / "matched.csv")
        matched_figure(per_seed, table, out_dir / "matched.png")
        for r in table.itertuples():
            if r.law != REFERENCE and not math.isfinite(r.ratio_to_reference):
                echo(f"  {r.task}, noise {r.noise_std_rad:g}: {r.law}: {r.verdict}")
            elif r.law != REFERENCE:
                echo(f"  {r.task}, noise {r.noise_std_rad:g}: {r.law} / {REFERENCE} = {r.ratio_to_reference:.3g} "
                     f"[{r.ratio_ci_low:.3g}, {r.ratio_ci_high:.3g}]: {r.verdict}")
        if montecarlo_samples and 0.0 in levels and "T1" in tasks:  # the random plants are T1's pendulum
            montecarlo(table[table["task"] == "T1"], per_seed[per_seed["task"] == "T1"], out_dir, fmu_dir, client,
                       montecarlo_samples, echo, progress)
    return table


REFERENCE = "ESO-STA"  # the strongest baseline: every law's ratio is to it


def _search_row(name: str, level: float, seed: int, budget: float, table: pd.DataFrame, wall_s: float) -> dict:
    """One search's row of matched_seeds.csv: its best trial within the budget (or none)."""
    space = table.attrs["space"]
    ok = table[table["status"] == "ok"]
    best = ok.loc[ok["objective"].idxmin()] if len(ok) else None
    return {"law": name, "noise_std_rad": level, "seed": seed, "trials": len(table),
            "search_space": "; ".join(f"{k} [{lo:.3g}, {hi:.3g}]" for k, (lo, hi) in space.items()),
            "budget_tv_u_per_s": budget, "within_budget": len(ok),
            "best_trial": int(best["trial"]) if best is not None else -1,
            **{m: (best[m] if best is not None else math.nan) for m in ("IAE", "ITAE", "ISE", "tv_u_per_s")},
            "gains": "-" if best is None else ("the starting gains (trial 0)" if best["trial"] == 0 else
                                               ", ".join(f"{k}={best[k]:.4g}" for k in space)),
            "search_wall_s": wall_s}


def best_so_far(table: pd.DataFrame, name: str, level: float, seed: int) -> pd.DataFrame:
    """One search's convergence: after each trial, the best objective within the budget so far (NaN before the
    first such trial)."""
    ordered = table.sort_values("trial")
    objective = ordered["objective"].where(ordered["status"] == "ok")
    return pd.DataFrame({"law": name, "noise_std_rad": level, "seed": seed, "trial": ordered["trial"].to_numpy(),
                         "best_so_far": objective.cummin().ffill().to_numpy()})


def convergence(curves: pd.DataFrame) -> pd.DataFrame:
    """matched_convergence.csv: per law, level and trial count, the median over the seeds of the best so far
    and its range (min, max): whether more trials would still change the table."""
    grouped = curves.groupby(["task", "law", "noise_std_rad", "trial"], sort=False)["best_so_far"]
    return pd.DataFrame({"median": grouped.median(), "min": grouped.min(), "max": grouped.max()}).reset_index()


def summarize(per_seed: pd.DataFrame, reference: str = REFERENCE) -> pd.DataFrame:
    """matched.csv: per task, law and level, the best IAE over the seeds (median, quartiles, range, bootstrap interval
    of the median), the ratio of its geometric mean to the reference's with its interval, the verdict the
    interval allows, and how many seeds' winners are stable at 30 s with 1 ms and 2 ms steps."""
    from hosmc.studies.statistics import ratio_of, spread

    rows = []
    if "task" not in per_seed:
        per_seed = per_seed.assign(task="T1")
    for (task, level, name), group in per_seed.groupby(["task", "noise_std_rad", "law"], sort=False):
        values = group["IAE"].tolist()
        s = spread(values)
        ref = per_seed[(per_seed["task"] == task) & (per_seed["noise_std_rad"] == level) &
                       (per_seed["law"] == reference)]["IAE"].tolist()
        r = ratio_of(values, ref) if ref and name != reference else None
        rows.append({"task": task, "law": name, "noise_std_rad": level, "seeds": len(group),
                     "trials": int(group["trials"].max()),
                     "budget_tv_u_per_s": float(group["budget_tv_u_per_s"].iloc[0]),
                     "seeds_within_budget": int((group["best_trial"] >= 0).sum()),
                     "IAE_median": s.median, "IAE_q1": s.q1, "IAE_q3": s.q3, "IAE_min": s.low, "IAE_max": s.high,
                     "IAE_median_ci_low": s.ci_low, "IAE_median_ci_high": s.ci_high,
                     "ratio_to_reference": r.ratio if r else (1.0 if name == reference else math.nan),
                     "ratio_ci_low": r.ci_low if r else math.nan, "ratio_ci_high": r.ci_high if r else math.nan,
                     "verdict": r.verdict(name, reference) if r else ("the reference" if name == reference else
                                                                     f"no {reference} at this level"),
                     **{key: int(group[key].fillna(False).astype(bool).sum()) for key in RERUNS if key in group},
                     "search_wall_s": float(group["search_wall_s"].sum())})
    return pd.DataFrame(rows)


def law_line(r) -> str:
    """One law's summary at a level, for the terminal."""
    stable = ", ".join(f"{k[7:]} {int(getattr(r, k, 0))}/{r.seeds}" for k in RERUNS)
    if not r.seeds_within_budget:
        return f"{r.law:>17}: nothing within the budget in {r.seeds} seeds"
    return (f"{r.law:>17}: IAE median {r.IAE_median:.4g} [{r.IAE_median_ci_low:.4g}, {r.IAE_median_ci_high:.4g}], "
            f"range {r.IAE_min:.4g}-{r.IAE_max:.4g} over {r.seeds_within_budget}/{r.seeds} seeds; stable {stable}")


def median_seed(per_seed: pd.DataFrame, law: str, level: float = 0.0) -> int | None:
    """The seed whose best IAE is the law's median (the lower of the middle two): its typical tuning."""
    group = per_seed[(per_seed["law"] == law) & (per_seed["noise_std_rad"] == level) & (per_seed["best_trial"] >= 0)]
    if group.empty:
        return None
    ordered = group.sort_values(["IAE", "seed"])
    return int(ordered.iloc[(len(ordered) - 1) // 2]["seed"])


def reruns(path: Path, fmu_dir: Path, budget: float, client, run_timeout_s: float | None = None) -> dict[str, dict]:
    """The RERUNS of a tuned scenario on the cluster (its FMUs shipped): each one's stability verdict; a rerun
    that killed its run process or timed out is not stable."""
    from hosmc.api import with_changes
    from hosmc.runner import fmu_paths
    from hosmc.studies.runhost import call_shipped
    from hosmc.studies.shipment import Shipment, ship

    shipment, tasks = Shipment(), {}
    for key, (h_s, step) in RERUNS.items():
        scenario = with_changes(load_scenario(path), stop_time=h_s, step_size=step)
        tasks[key] = shipment.task("hosmc.studies.matched:stability", scenario, fmu_paths(scenario, fmu_dir), budget)
    ship(client, shipment)
    limit = run_timeout_s or RUN_TIMEOUT_S
    futures = {key: client.submit(call_shipped, task, limit, pure=False) for key, task in tasks.items()}
    verdicts = {}
    for key, future in futures.items():
        outcome, value = future.result()
        verdicts[key] = value if outcome == "ok" else {"stable": False, "tail_max_abs_e": math.nan,
                                                      "tail_tv_u_per_s": math.nan, "completed": False}
    return verdicts


def montecarlo(table: pd.DataFrame, per_seed: pd.DataFrame, out_dir: Path, fmu_dir: Path, client, samples: int,
               echo, progress: bool) -> None:
    """The neuro-adaptive law of the lowest median IAE, ESO-STA and the paper's law, each at the gains of its
    median seed (no noise), on the random plants of the montecarlo_uncertainty sweep: falls, IAE median and p90
    (montecarlo.csv)."""
    from dataclasses import replace

    from hosmc.studies.sweep import expand, load_sweep, run_settings

    clean = table[(table["noise_std_rad"] == 0.0) & (table["seeds_within_budget"] > 0)]
    neuro = clean[clean["law"].isin(NEURO_ADAPTIVE)]
    if neuro.empty:
        return
    chosen = [neuro.loc[neuro["IAE_median"].idxmin(), "law"], REFERENCE, PAPER_LAW]
    chosen = list(dict.fromkeys(c for c in chosen if c in set(clean["law"])))
    folder = out_dir / "matched" / "T1" / "noise0"
    scenarios = {name: str(folder / name / f"seed{median_seed(per_seed, name)}" / "best.toml") for name in chosen}
    sweep = replace(load_sweep("montecarlo_uncertainty"), samples=samples, grid={"scenario": list(scenarios.values())})
    runs = expand(sweep)
    frame = run_settings(runs, folder, fmu_dir, client=client, progress=progress, description="compare: Monte Carlo")
    frame["law"] = frame["scenario"].map({path: name for name, path in scenarios.items()})
    ok = frame[frame["status"] == "ok"]
    summary = pd.DataFrame([{"law": name, "runs": int((frame["law"] == name).sum()),
                             "fell": int(frame.loc[frame["law"] == name, "fell"].sum()),
                             "failed": int((frame.loc[frame["law"] == name, "status"] != "ok").sum()),
                             "IAE_median": ok.loc[ok["law"] == name, "IAE"].median(),
                             "IAE_p90": ok.loc[ok["law"] == name, "IAE"].quantile(0.9)} for name in chosen])
    write_csv_atomically(frame, out_dir / "montecarlo_runs.csv")
    write_csv_atomically(summary, out_dir / "montecarlo.csv")
    echo(f"Monte Carlo at each law's median-seed gains ({samples} random plants, common random numbers):")
    for r in summary.itertuples():
        echo(f"  {r.law:>17}: {r.fell}/{r.runs} fell, IAE median {r.IAE_median:.4g}, p90 {r.IAE_p90:.4g}")
