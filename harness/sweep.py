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

Each worker process keeps its FMU instances and resets them between runs; a run that fails is recorded
with its error and never stops the study; results do not depend on the number of workers.
"""
from __future__ import annotations

import itertools
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import ScenarioError
from .metrics import METRIC_NAMES, compute_metrics
from .scenario import Noise, Scenario, load_scenario, read_toml, resolve_scenario_path
from .signals import Step

BUILTIN_SWEEPS = Path(__file__).resolve().parent / "sweeps"


@dataclass(frozen=True)
class Sweep:
    path: str
    base: str
    seed: int
    samples: int
    grid: dict
    random: dict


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
        _check_key(file, f"random.{key}", key)
        if key == "scenario" or not isinstance(spec, dict):
            raise ScenarioError(file, f"random.{key}", "must be a table such as { uniform = [lo, hi] }")
        kinds = [k for k in spec if k in ("uniform", "normal")]
        extra = set(spec) - {"uniform", "normal", "min", "max"}
        if len(kinds) != 1 or extra:
            raise ScenarioError(file, f"random.{key}", "needs exactly one of uniform = [lo, hi] or "
                                                       "normal = [mean, std], and optionally min, max")
        pair = spec[kinds[0]]
        if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(v, (int, float)) for v in pair)):
            raise ScenarioError(file, f"random.{key}.{kinds[0]}", "must be a list of two numbers")
    seed, samples = data.get("seed", 0), data.get("samples", 1)
    for key, value in (("seed", seed), ("samples", samples)):
        if isinstance(value, bool) or not isinstance(value, int) or value < (1 if key == "samples" else 0):
            raise ScenarioError(file, key, "must be a non-negative integer" if key == "seed" else
                                "must be a positive integer")
    return Sweep(file, base or "", seed, samples, grid, random_)


def _check_key(file: str, where: str, key: str) -> None:
    ok = key == "scenario" or key in ("run.step_size_s", "run.horizon_s", "disturbance.amplitude",
                                      "disturbance.time_s") or key.startswith("noise.") or \
        (key.count(".") >= 1 and not key.startswith(("run.", "disturbance.")))
    if not ok:
        raise ScenarioError(file, where, f"cannot vary {key!r} (see the sweep format in harness/sweep.py)")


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


def apply(settings: dict, base_dir: Path) -> Scenario:
    """The scenario of one run: the base with every varied value put in."""
    beside = base_dir / settings["scenario"]  # a file next to the sweep, else a built-in name
    scenario = load_scenario(beside if beside.exists() else resolve_scenario_path(settings["scenario"]))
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
            fmus[inst] = replace(fmus[inst], parameters={**fmus[inst].parameters, param: value})
    steps = run.horizon_s / run.step_size_s
    if abs(steps - round(steps)) > 1e-6:
        raise ScenarioError(scenario.path, "run.step_size_s", f"{run.horizon_s} s is not a whole number of "
                                                              f"steps of {run.step_size_s} s")
    return replace(scenario, fmus=tuple(fmus[f.name] for f in scenario.fmus), run=run,
                   disturbances=tuple(disturbances), noise=tuple(noise))


_WORKER_SLAVES: dict = {}  # per worker process: FMU instances kept and reset between runs


def run_one(settings: dict, base_dir: str, fmu_dir: str) -> dict:
    """One run on a worker: its settings, every metric, status, error and wall time (never raises)."""
    from .runner import run_scenario

    start = time.perf_counter()
    row = dict(settings, label=str(settings.get("scenario", "")), fell=False)
    try:
        scenario = apply(settings, Path(base_dir))
        row["label"] = scenario.label
        result = run_scenario(scenario, Path(fmu_dir), slave_cache=_WORKER_SLAVES)
        m = scenario.metrics
        if len(result.frame) > 1:
            row.update(compute_metrics(result.frame, m.output, m.control, settle_band=m.settle_band))
            fallen = [c for c in result.frame if c.endswith(".fallen")]  # the plant says the pole fell
            row["fell"] = bool(fallen) and bool(result.frame[fallen].to_numpy().any())
        row["status"] = "ok" if result.completed else "failed"
        row["error"] = "" if result.completed else str(result.failure)
        row["stopped_at_s"] = result.stopped_at_s if not result.completed else math.nan
    except Exception as err:  # a run that cannot even start is recorded, the study goes on
        row.update(status="failed", error=f"{type(err).__name__}: {err}", stopped_at_s=math.nan)
    row["wall_time_s"] = time.perf_counter() - start
    return row


def run_sweep(sweep: Sweep, fmu_dir: Path, workers: int = 2, scheduler: str | None = None,
              progress: bool = True) -> pd.DataFrame:
    """Every run of the sweep on Dask (a local cluster of worker processes, or an existing scheduler)."""
    return run_settings(expand(sweep), Path(sweep.path).resolve().parent, fmu_dir, workers, scheduler, progress)


def run_settings(runs: list[dict], base_dir: Path, fmu_dir: Path, workers: int = 2, scheduler: str | None = None,
                 progress: bool = True) -> pd.DataFrame:
    """Runs given by their settings (see `expand`) on Dask; one row each, in the order given."""
    from dask.distributed import Client, LocalCluster, as_completed

    from .runner import builtin_fmu_path

    fmu_dir = Path(fmu_dir)
    for name in ("ArbfnnHosmc", "CartPole"):  # built before the workers start, not by each of them
        builtin_fmu_path(fmu_dir, name, None)
    base_dir = str(base_dir)
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0")
        client = Client(cluster)
    try:
        futures = [client.submit(run_one, settings, base_dir, str(fmu_dir), pure=False) for settings in runs]
        rows, done, start = [], 0, time.perf_counter()
        for future in as_completed(futures):
            rows.append(future.result())
            done += 1
            if progress:
                bar = "#" * (30 * done // len(runs))
                sys.stderr.write(f"\r[{bar:<30}] {done}/{len(runs)} runs, {time.perf_counter() - start:6.1f} s")
                sys.stderr.flush()
        if progress:
            sys.stderr.write("\n")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    frame = pd.DataFrame(rows).sort_values("run").reset_index(drop=True)
    ordered = [c for c in frame if c not in METRIC_NAMES + ("status", "error", "stopped_at_s", "wall_time_s")]
    return frame[ordered + [c for c in METRIC_NAMES if c in frame] + ["status", "error", "stopped_at_s",
                                                                        "wall_time_s"]]


def plot_sweep(frame: pd.DataFrame, sweep: Sweep, out_dir: Path) -> list[Path]:
    """Metric distributions per controller, and a stability map when the grid has two numeric axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    ok = frame[frame["status"] == "ok"]
    labels = list(dict.fromkeys(frame.get("label", pd.Series(dtype=str)).dropna()))
    if labels and len(ok):
        fig, axes = plt.subplots(1, 3, figsize=(13, 4))
        for ax, metric in zip(axes, ("IAE", "ISE", "tv_u_per_s")):
            data = [ok[ok["label"] == label][metric].dropna() for label in labels]
            ax.boxplot(data, showfliers=True)
            ax.set_xticks(range(1, len(labels) + 1), labels, rotation=15, fontsize=8)
            ax.set_yscale("log")
            ax.set_title(metric)
            ax.grid(alpha=0.3)
        failed = {label: int(((frame["label"] == label) & (frame["status"] != "ok")).sum()) for label in labels}
        fig.suptitle(f"{len(frame)} runs; failed: " + ", ".join(f"{k} {v}" for k, v in failed.items()))
        fig.tight_layout()
        written.append(out_dir / "distributions.png")
        fig.savefig(written[-1], dpi=100)
        plt.close(fig)
    numeric = [k for k in sweep.grid if k != "scenario" and all(isinstance(v, (int, float)) for v in sweep.grid[k])]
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
