"""Batch studies: parameter sweeps and Monte Carlo runs of a base scenario, executed on Dask.

A sweep file (TOML) names a base scenario and what to vary:

    base = "T1_arbfnn"            # a scenario file (relative to the sweep file) or a built-in name
    seed = 1                      # every random draw and every noise sequence follows from it
    samples = 1                   # random draws per grid point (Monte Carlo)
    [grid]                        # cartesian product of these lists
    scenario = ["T1_pid", "T1_drsmc", "T1_arbfnn"]   # replaces base
    "run.step_size_s" = [0.001, 0.002]
    "controller.k_2" = [100.0, 150.0]
    [random]                      # drawn per sample: uniform = [lo, hi] or normal = [mean, std] (+ min, max)
    "plant.pole_mass_kg" = { uniform = [0.2, 0.3] }

Keys: `scenario`; `run.step_size_s`, `run.horizon_s`; `<instance>.<parameter>` (any FMU parameter);
`disturbance.amplitude`, `disturbance.time_s` (the scenario's first step disturbance, in its target's unit:
N m for the pendulum's tau_d);
`noise.<instance>.<input>` (std of seeded Gaussian noise on that input). Sample i uses the same random
draws at every grid point (common random numbers), so laws compare on the same plants.

The client ships every run's files to the cluster (shipment.py: no worker needs the client's folders);
each worker thread runs its runs in a run process that keeps its FMU instances and resets them between runs
(runhost.py); a run that fails is recorded with its error and never stops the study; results do not depend
on the number of workers. Every finished run is appended to a journal as it completes (one JSON line,
synced), so a study that is killed keeps its finished runs and `--resume` runs only the missing ones. A run
that kills its run process (a native crash in an FMU, an out-of-memory kill) is tried once more in a fresh
one, then recorded as failed with the signals.
"""
from __future__ import annotations

import contextlib
import itertools
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from hosmc.config.scenario import Noise, Scenario, load_scenario, read_toml, resolve_scenario_path, with_parameter
from hosmc.errors import ScenarioError
from hosmc.fmu_common.signals import Step
from hosmc.master.execution import whole_steps
from hosmc.progress import bar
from hosmc.studies.cluster import dask_client, failed_row, settle
from hosmc.studies.journal import Journal
from hosmc.studies.limits import MAX_RUNS, NO_WORKER_WAIT_S, RUN_TIMEOUT_S
from hosmc.studies.metrics import METRIC_NAMES, scored

if TYPE_CHECKING:  # shipment imports distributed: the run processes that import this module never need it
    from hosmc.studies.shipment import Shipment, Task

SETTLE_MARGIN_S = 60.0  # the run process keeps the time limit; the loop's backstop waits this much longer

BUILTIN_SWEEPS = Path(__file__).resolve().parent.parent / "config" / "sweeps"


@dataclass(frozen=True)
class Sweep:
    path: str
    base: str
    seed: int
    samples: int
    grid: dict
    random: dict


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_random(file: str, key: str, spec) -> None:
    """One [random] entry: uniform = [lo, hi] (lo <= hi) or normal = [mean, std] (std >= 0), with finite
    numbers, and optional finite min <= max."""
    _check_key(file, f"random.{key}", key)
    if key == "scenario" or not isinstance(spec, dict):
        raise ScenarioError(file, f"random.{key}", "must be a table such as { uniform = [lo, hi] }")
    kinds = [k for k in spec if k in ("uniform", "normal")]
    if len(kinds) != 1 or set(spec) - {"uniform", "normal", "min", "max"}:
        raise ScenarioError(file, f"random.{key}", "needs exactly one of uniform = [lo, hi] or "
                                                   "normal = [mean, std], and optionally min, max")
    pair, where = spec[kinds[0]], f"random.{key}.{kinds[0]}"
    if not (isinstance(pair, list) and len(pair) == 2 and all(_finite(v) for v in pair)):
        raise ScenarioError(file, where, "must be a list of two finite numbers")
    if kinds[0] == "uniform" and pair[0] > pair[1]:
        raise ScenarioError(file, where, f"the bounds are reversed: [{pair[0]!r}, {pair[1]!r}] (low first)")
    if kinds[0] == "normal" and pair[1] < 0:
        raise ScenarioError(file, where, f"the standard deviation {pair[1]!r} is negative")
    for bound in ("min", "max"):
        if bound in spec and not _finite(spec[bound]):
            raise ScenarioError(file, f"random.{key}.{bound}", "must be a finite number")
    if "min" in spec and "max" in spec and spec["min"] > spec["max"]:
        raise ScenarioError(file, f"random.{key}.min", f"is above max = {spec['max']!r}")


def load_sweep(path: str | Path) -> Sweep:
    p = Path(path)
    if not p.exists() and (BUILTIN_SWEEPS / f"{p.stem}.toml").exists():
        p = BUILTIN_SWEEPS / f"{p.stem}.toml"
    file = str(p)
    data = read_toml(p)
    unknown = sorted(set(data) - {"base", "seed", "samples", "grid", "random"})
    if unknown:
        raise ScenarioError(file, unknown[0], "unknown key")
    base = data.get("base")
    grid, random_ = data.get("grid", {}), data.get("random", {})
    if not isinstance(base, str) and "scenario" not in grid:
        raise ScenarioError(file, "base", "is required (a scenario), unless grid.scenario lists them")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ScenarioError(file, f"grid.{key}", "must be a non-empty list")
        _check_key(file, f"grid.{key}", key)
    for key, spec in random_.items():
        _check_random(file, key, spec)
    seed, samples = data.get("seed", 0), data.get("samples", 1)
    for key, value in (("seed", seed), ("samples", samples)):
        if isinstance(value, bool) or not isinstance(value, int) or value < (1 if key == "samples" else 0):
            raise ScenarioError(file, key, "must be a non-negative integer" if key == "seed" else
                                "must be a positive integer")
    count = math.prod(len(values) for values in grid.values()) * samples
    if count > MAX_RUNS:  # expanded up front: a study of 10^8 runs would sit there, silent, filling memory
        raise ScenarioError(file, "samples" if samples > 1 else "grid", f"the study has {count:.3g} runs, more "
                            f"than the {MAX_RUNS:.0e} one study holds: split it into several")
    return Sweep(file, base or "", seed, samples, grid, random_)


def _check_key(file: str, where: str, key: str) -> None:
    ok = key == "scenario" or key in ("run.step_size_s", "run.horizon_s", "disturbance.amplitude",
                                      "disturbance.time_s") or key.startswith("noise.") or \
        (key.count(".") >= 1 and not key.startswith(("run.", "disturbance.")))
    if not ok:
        raise ScenarioError(file, where, f"cannot vary {key!r} (see the sweep format in docs/guide.md)")


def expand(sweep: Sweep) -> list[dict]:
    """Every run's settings, in a fixed order: the grid's cartesian product times the samples."""
    keys = list(sweep.grid)
    runs = []
    for point in itertools.product(*(sweep.grid[k] for k in keys)):
        for sample in range(sweep.samples):
            rng = np.random.default_rng([sweep.seed, sample])  # the same draws at every grid point
            settings = dict(zip(keys, point))
            for key, spec in sorted(sweep.random.items()):
                if "uniform" in spec:
                    value = float(rng.uniform(*spec["uniform"]))
                else:
                    value = float(rng.normal(*spec["normal"]))
                value = min(max(value, spec.get("min", -math.inf)), spec.get("max", math.inf))
                settings[key] = value
            settings.setdefault("scenario", sweep.base)
            runs.append({"run": len(runs), "sample": sample, "seed": sweep.seed * 1_000_003 + sample, **settings})
    return runs


def base_scenario(name: str, base_dir: Path) -> Scenario:
    """The scenario a run's settings name: a file next to the sweep, else a built-in name."""
    beside = Path(base_dir) / name
    return load_scenario(beside if beside.exists() else resolve_scenario_path(name))


def apply(settings: dict, base_dir: Path) -> Scenario:
    """The scenario of one run: the base with every varied value put in."""
    return apply_to(base_scenario(settings["scenario"], base_dir), settings)


def apply_to(scenario: Scenario, settings: dict) -> Scenario:
    """`scenario` with the varied values of one run's settings put in (no file is read: runs on a worker)."""
    fmus = {f.name: f for f in scenario.fmus}
    run, disturbances, noise = scenario.run, list(scenario.disturbances), list(scenario.noise)
    for key, value in settings.items():
        if key in ("run", "sample", "seed", "scenario", "law_name"):
            continue
        if key == "run.step_size_s":
            run = replace(run, step_size_s=float(value))
        elif key == "run.horizon_s":
            run = replace(run, horizon_s=float(value))
        elif key.startswith("disturbance."):
            if not disturbances or not isinstance(disturbances[0].signal, Step):
                raise ScenarioError(scenario.path, key, "the scenario has no step disturbance to vary")
            field = key.split(".", 1)[1]
            disturbances[0] = replace(disturbances[0], signal=replace(disturbances[0].signal, **{field: float(value)}))
        elif key.startswith("noise."):
            noise.append(Noise(key.split(".", 1)[1], float(value), int(settings["seed"])))
        else:
            inst, _, param = key.partition(".")
            if inst not in fmus:
                raise ScenarioError(scenario.path, key, f"no instance {inst!r} in the scenario")
            fmus[inst] = with_parameter(fmus[inst], param, value)
    if whole_steps(run.horizon_s, run.step_size_s) is None:
        raise ScenarioError(scenario.path, "run.step_size_s", f"{run.horizon_s} s is not a whole number of "
                                                              f"steps of {run.step_size_s} s")
    return replace(scenario, fmus=tuple(fmus[f.name] for f in scenario.fmus), run=run,
                   disturbances=tuple(disturbances), noise=tuple(noise))


_WORKER_SLAVES: dict = {}  # per run process: FMU instances kept and reset between runs


def _label(base_label: str, settings: dict) -> str:
    laws = [v for k, v in settings.items() if k.endswith(".law")]
    return f"{base_label} ({laws[0] if isinstance(laws[0], str) else f'law {laws[0]}'})" if laws else base_label


def run_label(settings: dict, base_dir: str | Path) -> str:
    """What a run is summarised under: its scenario's label, with the law when the study varies it by key."""
    try:
        label = base_scenario(settings["scenario"], Path(base_dir)).label
    except (ScenarioError, OSError):
        label = Path(str(settings.get("scenario", ""))).stem
    return _label(label, settings)


def run_shipped(base: Scenario, paths: dict[str, Path], settings: dict, label: str) -> dict:
    """One run of the base scenario with its settings on the FMUs at `paths`: its settings, every metric,
    status, error and wall time (never raises). What a worker's run process calls (runhost.py)."""
    from hosmc.runner import run_scenario

    start = time.perf_counter()
    row = dict(settings, label=label, fell=False)
    try:
        scenario = apply_to(base, settings)
        result = run_scenario(scenario, None, slave_cache=_WORKER_SLAVES, paths=paths)
        m = scenario.metrics
        if len(result.frame) > 1:
            row.update(scored(result.frame, m))
            fallen = [c for c in result.frame if c.endswith(".fallen")]  # the plant says the pole fell
            row["fell"] = bool(fallen) and bool(result.frame[fallen].to_numpy().any())
        row["status"] = "ok" if result.completed else "failed"
        row["error"] = "" if result.completed else str(result.failure)
        row["stopped_at_s"] = result.stopped_at_s if not result.completed else math.nan
    except Exception as err:  # a run that cannot even start is recorded, the study goes on
        row.update(status="failed", error=f"{type(err).__name__}: {err}", stopped_at_s=math.nan)
    row["wall_time_s"] = time.perf_counter() - start
    return row


def run_one(settings: dict, base_dir: str, fmu_dir: str) -> dict:
    """One run in this process, its files read from base_dir and fmu_dir (never raises)."""
    from hosmc.runner import fmu_paths

    label = run_label(settings, base_dir)
    try:
        base = base_scenario(settings["scenario"], Path(base_dir))
        paths = fmu_paths(base, Path(fmu_dir))
    except Exception as err:
        return failed_row(settings, label, f"{type(err).__name__}: {err}")
    return run_shipped(base, paths, settings, label)


def run_task(task: Task, settings: dict, label: str, timeout_s: float) -> dict:
    """One run on a worker, in its run process (runhost.py), from the files shipped to it (never raises)."""
    from hosmc.studies.runhost import ATTEMPTS, call_shipped

    outcome, value = call_shipped(task, timeout_s)
    if outcome == "ok":
        return value
    if outcome == "died":
        return failed_row(settings, label, f"run process died ({', '.join(value)}): the run killed its process "
                          f"{ATTEMPTS} times (a native crash in an FMU, or an out-of-memory kill)")
    if outcome == "timeout":
        return failed_row(settings, label, f"timed out: still running after {timeout_s:g} s (--run-timeout); its "
                          "run process was killed", status="timeout")
    return failed_row(settings, label, value)


def check_keys(sweep: Sweep, fmu_dir: Path) -> None:
    """Every varied key resolved against the FMUs of every scenario the sweep runs, before the first run: a
    mistyped key is one ScenarioError naming it, not a study in which every run fails."""
    from hosmc.master.slave import named_variables
    from hosmc.runner import fmu_paths

    base_dir = Path(sweep.path).resolve().parent
    first: dict[str, dict] = {}
    for settings in expand(sweep):
        first.setdefault(settings["scenario"], settings)
    for settings in first.values():
        scenario = apply(settings, base_dir)
        paths = fmu_paths(scenario, Path(fmu_dir))
        variables = {name: named_variables(path) for name, path in paths.items()}
        for key in [*sweep.grid, *sweep.random]:
            if key == "scenario" or key.startswith(("run.", "disturbance.")):
                continue
            noise = key.startswith("noise.")
            inst, _, var = (key[len("noise."):] if noise else key).partition(".")
            need = "input" if noise else "parameter"
            found = variables.get(inst, {}).get(var)
            if found is None or found.causality != need:
                where = f"grid.{key}" if key in sweep.grid else f"random.{key}"
                owner = f"{paths[inst].name} (instance {inst} of {Path(scenario.path).name})" if inst in paths else \
                    f"{Path(scenario.path).name}, which has no instance {inst!r}"
                raise ScenarioError(sweep.path, where, f"{owner} has no {need} {var!r}" if inst in paths else owner)


def run_sweep(sweep: Sweep, fmu_dir: Path, workers: int = 2, scheduler: str | None = None,
              progress: bool = True, journal: Path | None = None, resume: bool = False,
              overwrite: bool = False, run_timeout_s: float = RUN_TIMEOUT_S) -> pd.DataFrame:
    """Every run of the sweep on Dask (a local cluster of worker processes, or an existing scheduler), its
    keys checked first."""
    check_keys(sweep, fmu_dir)
    return run_settings(expand(sweep), Path(sweep.path).resolve().parent, fmu_dir, workers, scheduler, progress,
                        journal, resume, overwrite=overwrite, run_timeout_s=run_timeout_s)


def pack(runs: list[dict], base_dir: Path, fmu_dir: Path, shipment: Shipment) -> dict[int, Task | dict]:
    """Every run's Task (its base scenario and FMUs added to `shipment`, the built-in FMUs built here, once),
    or the failed row of a run whose scenario cannot be loaded (recorded without a worker)."""
    from hosmc.runner import fmu_paths

    bases: dict[str, tuple] = {}
    packed: dict[int, Task | dict] = {}
    for settings in runs:
        name = settings["scenario"]
        if name not in bases:
            try:
                base = base_scenario(name, base_dir)
                bases[name] = (shipment.task("hosmc.studies.sweep:run_shipped", base, fmu_paths(base, fmu_dir)),
                               base.label)
            except Exception as err:  # the run records why it cannot start
                bases[name] = (f"{type(err).__name__}: {err}", Path(str(name)).stem)
        task, label = bases[name]
        label = _label(label, settings)
        packed[settings["run"]] = failed_row(settings, label, task) if isinstance(task, str) else \
            replace(task, args=(settings, label))
    return packed


def run_settings(runs: list[dict], base_dir: Path, fmu_dir: Path, workers: int = 2, scheduler: str | None = None,
                 progress: bool = True, journal: Path | Journal | None = None, resume: bool = False,
                 description: str = "sweep", client=None, shown=None, overwrite: bool = False,
                 run_timeout_s: float = RUN_TIMEOUT_S, no_worker_wait_s: float = NO_WORKER_WAIT_S,
                 say_resume: bool = True) -> pd.DataFrame:
    """Runs given by their settings (see `expand`) on Dask; one row each, in the order given. With a
    `journal` (a path, or a Journal kept across calls), each finished row is appended to it; with `resume`,
    the runs it holds are not run again (said on stderr unless `say_resume` is False: a caller that calls
    in batches, as tune, says it once). A `client` (see `dask_client`) is used instead of a new cluster, and
    `shown` (a progress bar) instead of a new bar. Never waits for ever (cluster.settle: a per-run time limit, and a
    bounded wait for workers)."""

    book = journal if isinstance(journal, Journal) else \
        Journal(journal, resume, overwrite) if journal is not None else None
    if book is not None:
        book.check(runs)
    pending = [r for r in runs if book is None or r["run"] not in book.done]
    rows = [book.done[r["run"]] for r in runs if book is not None and r["run"] in book.done]
    if book is not None and rows and resume and say_resume:  # said without a bar: why fewer runs follow
        sys.stderr.write(f"resuming: {len(rows)} of {len(runs)} runs recorded in {book.path}, {len(pending)} to "
                         "run\n")
    fmu_dir = Path(fmu_dir)
    if pending:
        from hosmc.studies.shipment import Shipment, ship

        shipment = Shipment()
        packed = pack(pending, Path(base_dir), fmu_dir, shipment)
        with contextlib.ExitStack() as stack:
            if shown is None:
                shown = stack.enter_context(bar(len(pending), description, progress))
            unstartable = [packed[s["run"]] for s in pending if isinstance(packed[s["run"]], dict)]
            for row in unstartable:
                rows.append(row)
                if book is not None:
                    book.add(row)
                shown.update()
            jobs = [s for s in pending if not isinstance(packed[s["run"]], dict)]
            if jobs and client is None:
                client = stack.enter_context(dask_client(workers, scheduler))
            if jobs:
                ship(client, shipment)

            def submit(settings: dict):
                task = packed[settings["run"]]
                return client.submit(run_task, task, *task.args, run_timeout_s, pure=False)

            labels = {s["run"]: packed[s["run"]].args[1] for s in jobs}
            for _, row in settle(jobs, submit, client, lambda s: labels[s["run"]], run_timeout_s + SETTLE_MARGIN_S,
                                 no_worker_wait_s):
                rows.append(row)
                if book is not None:
                    book.add(row)
                shown.update()
    frame = pd.DataFrame(rows).sort_values("run").reset_index(drop=True)
    ordered = [c for c in frame if c not in METRIC_NAMES + ("status", "error", "stopped_at_s", "wall_time_s")]
    return frame[ordered + [c for c in METRIC_NAMES if c in frame] + ["status", "error", "stopped_at_s",
                                                                        "wall_time_s"]]


def most_common_error(frame: pd.DataFrame) -> str:
    """'N of M runs: <error>' for the error the failed runs share most (errors differ in their run's numbers
    less often than in their cause: the text is taken whole)."""
    failed = frame.loc[frame["status"] != "ok", "error"].fillna("").astype(str)
    if failed.empty:
        return ""
    counts = failed.value_counts()
    return f"{counts.iloc[0]} of {len(frame)} runs: {counts.index[0]}"


def summary_lines(frame: pd.DataFrame) -> list[str]:
    """The study's summary per label: runs, failures, falls, IAE median and p90, TV(u)/s median (a label
    none of whose runs finished says so), and the most common error when any run failed."""
    lines = []
    ok = frame[frame["status"] == "ok"]
    for label, group in frame.groupby("label", sort=False) if "label" in frame else []:
        good = ok[ok["label"] == label]
        head = f"{label:>16}: {len(group)} runs, {len(group) - len(good)} failed, {int(group['fell'].sum())} fell"
        if len(good) and "IAE" in good:
            lines.append(f"{head}, IAE median {good['IAE'].median():.4g} (p90 {good['IAE'].quantile(0.9):.4g}), "
                         f"TV(u)/s median {good['tv_u_per_s'].median():.4g}")
        else:
            lines.append(f"{head}: no run finished")
    if 0 < len(ok) < len(frame):  # when every run failed, the command says it as its error
        lines.append(f"most common error: {most_common_error(frame)}")
    return lines


def _base_point(sweep: Sweep, *keys: str) -> tuple[float, ...] | None:
    """The base scenario's own values of these varied keys (run.step_size_s, instance.parameter), if it has them."""
    if not sweep.base:
        return None
    try:
        scenario = apply({"scenario": sweep.base}, Path(sweep.path).resolve().parent)
    except ScenarioError:
        return None
    values = []
    for key in keys:
        if key == "run.step_size_s":
            values.append(scenario.run.step_size_s)
            continue
        inst, _, name = key.partition(".")
        value = next((f.parameters.get(name) for f in scenario.fmus if f.name == inst), None)
        if not isinstance(value, (int, float)):
            return None
        values.append(float(value))
    return tuple(values)


def _against_parameter(ax, ok: pd.DataFrame, labels: list, axis: str, metric: str, samples: int) -> None:
    """A metric's median against a swept parameter, one line per law, with the min-max band of the samples."""
    for label in labels:
        group = ok[ok["label"] == label].groupby(axis)[metric]
        line = ax.plot(group.median().index, group.median().to_numpy(), marker="o", label=label)
        if samples > 1:  # the spread over the random draws at each grid point
            ax.fill_between(group.min().index, group.min().to_numpy(), group.max().to_numpy(),
                            color=line[0].get_color(), alpha=0.15)
    ax.set_xlabel(axis + (" (median, min-max band over the samples)" if samples > 1 else ""))
    ax.legend(fontsize=7)


def plot_sweep(frame: pd.DataFrame, sweep: Sweep, out_dir: Path) -> list[Path]:
    """Metric distributions per controller, and a stability map when the grid has two numeric axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    ok = frame[frame["status"] == "ok"]
    labels = list(dict.fromkeys(frame.get("label", pd.Series(dtype=str)).dropna()))
    numeric = [k for k in sweep.grid if k != "scenario" and all(isinstance(v, (int, float)) for v in sweep.grid[k])]
    if labels and len(ok):
        fig, axes = plt.subplots(1, 3, figsize=(13, 4))
        for ax, metric in zip(axes, ("IAE", "ISE", "tv_u_per_s")):
            if numeric and numeric[0] in ok:  # a grid: the metric against the swept parameter, per law
                _against_parameter(ax, ok, labels, numeric[0], metric, sweep.samples)
            else:  # random draws only: their distribution per law
                ax.boxplot([ok[ok["label"] == label][metric].dropna() for label in labels], showfliers=True)
                ax.set_xticks(range(1, len(labels) + 1), labels, rotation=15, fontsize=8)
            if (ok[metric] > 0).any():  # a log axis needs a positive value (a TV of 0 everywhere has none)
                ax.set_yscale("log")
            ax.set_title(metric)
            ax.grid(alpha=0.3)
        failed = {label: int(((frame["label"] == label) & (frame["status"] != "ok")).sum()) for label in labels}
        fell = {label: int(frame.loc[frame["label"] == label, "fell"].astype(bool).sum()) for label in labels}
        fig.suptitle(f"{len(frame)} runs; failed: " + ", ".join(f"{k} {v}" for k, v in failed.items())
                     + "; plant fell: " + ", ".join(f"{k} {v}" for k, v in fell.items()), fontsize=9)
        fig.tight_layout()
        written.append(out_dir / "distributions.png")
        fig.savefig(written[-1], dpi=100)
        plt.close(fig)
    if len(numeric) >= 2:  # a stability map: accuracy and chattering over the first two numeric axes
        x_key, y_key = numeric[0], numeric[1]
        xs, ys = sorted(set(sweep.grid[x_key])), sorted(set(sweep.grid[y_key]))
        fig, axes = plt.subplots(1, 2, figsize=(13, 5))
        for ax, metric in zip(axes, ("IAE", "tv_u_per_s")):
            value = np.full((len(ys), len(xs)), np.nan)
            failed = np.zeros_like(value, dtype=bool)
            for (x, y), group in frame.groupby([x_key, y_key]):
                i, j = ys.index(y), xs.index(x)
                bad = (group["status"] != "ok") | group["fell"].astype(bool)
                failed[i, j] = bool(bad.any()) or metric not in group
                if not failed[i, j]:
                    value[i, j] = group[metric].median()
            image = ax.imshow(np.log10(value), origin="lower", aspect="auto", cmap="viridis")
            for i, j in zip(*np.nonzero(failed)):
                ax.text(j, i, "x", ha="center", va="center", color="red", fontsize=12)
            point = _base_point(sweep, x_key, y_key)
            if point is not None:  # the base scenario's own (the paper's) values, placed on the index axes
                ax.plot(np.interp(point[0], xs, range(len(xs))), np.interp(point[1], ys, range(len(ys))), marker="*",
                        markersize=16, color="white", markeredgecolor="black", label="the scenario's own gains")
                ax.legend(fontsize=8, loc="upper left")
            ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
            ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
            ax.set_xlabel(x_key)
            ax.set_ylabel(y_key)
            ax.set_title(f"log10 {metric} (red x: failed or fell)")
            fig.colorbar(image, ax=ax)
        fig.tight_layout()
        written.append(out_dir / "stability_map.png")
        fig.savefig(written[-1], dpi=100)
        plt.close(fig)
    return written
