"""`hosmc compare`: every law of the controller FMU on T1-T4, and the matched comparison (matched.py).

The paper compares its ARBFNN law with a PID and a switching SMC only. Here the strong, widely used
alternatives join: the super-twisting algorithm (STA), Levant's quasi-continuous controller (QC-HOSM) and
super-twisting with an extended-state observer (ESO-STA). Their gains are this project's choice (below),
the same in every table; the paper's three laws keep the paper's gains.

The ARBFNN variants (zeta surface, faster lumped-uncertainty estimation, leakage, tighter g bounds) run
with each table's paper gains, so that the paper-faithful law stays the default and stays reproducible.

A law that switches at the sample rate can always show a lower error, so the matched comparison
(matched.py) tunes every law with `hosmc tune` on T1 (and T2, T3, Duffing on request) with the same effort and
the same chattering budget, at two noise levels, and checks the winners over 30 s and at 2 ms.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from hosmc.config.scenario import BUILTIN_DIR
from hosmc.fmu_src.laws.registry import LAWS, law_class
from hosmc.results import write_csv_atomically
from hosmc.studies.limits import RUN_TIMEOUT_S
from hosmc.studies.sweep import run_settings


def _as_settings(law: str | None, parameters: dict) -> dict:
    """A law's declared parameters as sweep settings of the controller instance ("controller.X")."""
    return {**({"controller.law": law} if law else {}), **{f"controller.{k}": v for k, v in parameters.items()}}


# the laws the paper's scenario files do not cover, with the starting gains their modules declare (this
# project's tuning on T1, kept for every table), in the registry's order
NEW_LAWS = {law.name: _as_settings(law.name, law_class(law.number).starting_gains) for law in LAWS
            if law_class(law.number).starting_gains}
PAPER_LAWS = {"PID": "pid", "DrSMC": "drsmc", "ARBFNN-CrSMC": "arbfnn"}
# improvements of the laws (docs/control-laws.md suggests the ARBFNN law's) as named variants on the paper's gains
VARIANTS = {name: _as_settings(None, settings) for law in LAWS
            for name, settings in law_class(law.number).table_variants.items()}


def _settings(index: int, scenario: str, law: str, extra: dict) -> dict:
    fixed = NEW_LAWS.get(law, VARIANTS.get(law, {}))
    return {"run": index, "sample": 0, "seed": 0, "scenario": scenario, "law_name": law, **fixed, **extra}


def table_runs() -> list[dict]:
    runs = []
    for table in (1, 2, 3, 4):
        for law, suffix in PAPER_LAWS.items():
            runs.append(_settings(len(runs), f"T{table}_{suffix}", law, {}))
        for law in [*NEW_LAWS, *VARIANTS]:
            runs.append(_settings(len(runs), f"T{table}_arbfnn", law, {}))
    return runs


def _tidy(frame: pd.DataFrame) -> pd.DataFrame:
    frame = frame.copy()
    frame["table"] = frame["scenario"].str.slice(1, 2).astype(int)
    return frame


PAPER_LAW = "ARBFNN-CrSMC"


def plot_tradeoff(frame: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 6))
    markers = {1: "o", 2: "s", 3: "^", 4: "D"}
    for law, group in frame.groupby("law_name", sort=False):
        colour = None
        for _, row in group.iterrows():
            line = ax.scatter(row["tv_u_per_s"], row["IAE"], marker=markers[row["table"]], color=colour,
                              label=law if colour is None else None, s=45)
            colour = line.get_facecolor()[0]
    paper = frame[frame["law_name"] == PAPER_LAW]
    ax.scatter(paper["tv_u_per_s"], paper["IAE"], s=160, facecolors="none", edgecolors="black", linewidths=1.2,
               label=f"the paper's law ({PAPER_LAW})", zorder=3)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("chattering: total variation of u per second")
    ax.set_ylabel("IAE (rad s)")
    ax.set_title("accuracy against smoothness, T1-T4 (o T1, s T2, ^ T3, D T4)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def compare(out_dir: Path, fmu_dir: Path, workers: int = 2, search: bool = True, echo=print,
            resume: bool = False, progress: bool = False, trials: int = 120, montecarlo_samples: int = 30,
            overwrite: bool = False, run_timeout_s: float | None = None, seeds: int = 5,
            tasks: tuple[str, ...] = ("T1",), contenders: list[str] | None = None) -> pd.DataFrame:
    """Every law on T1-T4 (each finished run journalled in out_dir/compare_runs.jsonl; `resume` runs only the
    ones missing there), then the matched comparison (matched.py: matched.csv, montecarlo.csv; `resume`
    continues every search from its own journal)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tables = _tidy(run_settings(table_runs(), BUILTIN_DIR, fmu_dir, workers, progress=progress,
                                journal=out_dir / "compare_runs.jsonl", resume=resume, description="compare: laws",
                                overwrite=overwrite, run_timeout_s=run_timeout_s or RUN_TIMEOUT_S))
    columns = ["table", "law_name", "IAE", "ITAE", "ISE", "tv_u_per_s", "rms_du_dt", "max_abs_u", "overshoot",
               "settling_time_s", "fell", "status", "error"]
    write_csv_atomically(tables[columns].rename(columns={"law_name": "law"}), out_dir / "compare.csv")
    plot_tradeoff(tables, out_dir / "tradeoff.png")
    for table, group in tables.groupby("table"):
        echo(f"Table {table}: " + "; ".join(f"{r.law_name} IAE {r.IAE:.4g} TV {r.tv_u_per_s:.3g}"
                                            + (" (fell)" if r.fell else "") for r in group.itertuples()))
    if not search:
        return tables
    from hosmc.studies.matched import matched_comparison

    echo(f"\nMatched comparison on {', '.join(tasks)}: every law tuned with {trials} trials (hosmc tune) for each "
         f"of {seeds} seeds, TV(u)/s within the paper's ARBFNN gains' at each noise level")
    matched_comparison(out_dir, fmu_dir, trials=trials, workers=workers, seeds=seeds, echo=echo, progress=progress,
                       montecarlo_samples=montecarlo_samples, resume=resume, overwrite=overwrite,
                       run_timeout_s=run_timeout_s, tasks=tasks, contenders=contenders)
    return tables


