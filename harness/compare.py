"""`hosmc compare`: every law of the controller FMU on T1-T4, and a matched-smoothness comparison.

The paper compares its ARBFNN law with a PID and a switching SMC only. Here the strong, widely used
alternatives join: the super-twisting algorithm (STA), Levant's quasi-continuous controller (QC-HOSM) and
super-twisting with an extended-state observer (ESO-STA). Their gains are this project's choice (below),
the same in every table; the paper's three laws keep the paper's gains.

The ARBFNN variants (zeta surface, faster lumped-uncertainty estimation, leakage, tighter g bounds) run
with each table's paper gains, so that the paper-faithful law stays the default and stays reproducible.

A law that switches at the sample rate can always show a lower error, so the matched comparison gives
each law a scripted gain search on the batch engine (T1, grids below) and keeps its lowest IAE among the
gains whose chattering TV(u)/s stays within the budget: the TV(u)/s of the paper's ARBFNN gains on T1.
"""
from __future__ import annotations

import math
from pathlib import Path

import pandas as pd


from .scenario import BUILTIN_DIR
from .results import write_csv_atomically
from .sweep import run_settings

# the new laws' gains (this project's tuning on T1, kept for every table)
NEW_LAWS = {
    "STA": {"controller.law": "STA", "controller.r": 1, "controller.lambda_0": 5.0, "controller.lambda_I": 0.0,
            "controller.k_1": 15.0, "controller.sta_beta": 300.0},
    "QC-HOSM": {"controller.law": "QC-HOSM", "controller.qc_alpha": 150.0},
    "ESO-STA": {"controller.law": "ESO-STA", "controller.r": 1, "controller.lambda_0": 5.0, "controller.lambda_I": 0.0,
                "controller.k_1": 5.0, "controller.sta_beta": 20.0, "controller.eso_bandwidth": 100.0},
}
PAPER_LAWS = {"PID": "pid", "DrSMC": "drsmc", "ARBFNN-CrSMC": "arbfnn"}
# improvements of the ARBFNN law that docs/control-laws.md suggests, as named variants on the paper's gains
VARIANTS = {
    "ARBFNN-zeta": {"controller.surface_variant": 1, "controller.zeta_pole": 5.0},  # relative degree one
    "ARBFNN-fast-delta": {"controller.gamma_delta": 0.05},  # 20x faster lumped-uncertainty estimate
    "ARBFNN-leakage": {"controller.leakage": 1, "controller.leakage_gain": 0.01},  # sigma-modification
    "ARBFNN-tight-g": {"controller.g_min": 0.6, "controller.g_max": 2.5},  # better-conditioned g_hat
}
# the gain grids of the matched-smoothness search (on T1)
SEARCH = {
    "PID": ("T1_pid", {"controller.kp": [50.0, 100.0, 200.0, 400.0], "controller.kd": [20.0, 50.0, 100.0, 200.0]}),
    "DrSMC": ("T1_drsmc", {"controller.k_2": [5.0, 20.0, 50.0, 100.0, 150.0], "controller.k_1": [2.5, 10.0]}),
    "ARBFNN-CrSMC": ("T1_arbfnn", {"controller.k_1": [25.0, 50.0, 100.0, 200.0],
                                   "controller.k_2": [25.0, 50.0, 100.0, 150.0]}),
    "STA": ("T1_arbfnn", {"controller.k_1": [1.0, 2.0, 5.0, 10.0, 20.0],
                          "controller.sta_beta": [1.0, 5.0, 20.0, 100.0, 400.0]}),
    "QC-HOSM": ("T1_arbfnn", {"controller.qc_alpha": [25.0, 50.0, 100.0, 150.0, 300.0]}),
    "ESO-STA": ("T1_arbfnn", {"controller.eso_bandwidth": [50.0, 100.0, 200.0, 400.0],
                              "controller.sta_beta": [2.0, 5.0, 20.0], "controller.k_1": [2.0, 5.0]}),
}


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


def search_runs() -> list[dict]:
    import itertools

    runs = []
    for law, (scenario, grid) in SEARCH.items():
        keys = list(grid)
        for values in itertools.product(*(grid[k] for k in keys)):
            runs.append(_settings(len(runs), scenario, law, dict(zip(keys, values))))
    return runs


def _tidy(frame: pd.DataFrame) -> pd.DataFrame:
    frame = frame.copy()
    frame["table"] = frame["scenario"].str.slice(1, 2).astype(int)
    return frame


def matched(search: pd.DataFrame, budget: float) -> pd.DataFrame:
    """Per law: the lowest IAE among the gains within the chattering budget (and the gains)."""
    rows = []
    gain_columns = sorted({k for _, grid in SEARCH.values() for k in grid})
    for law in SEARCH:
        runs = search[(search["law_name"] == law) & (search["status"] == "ok") & ~search["fell"]]
        within = runs[runs["tv_u_per_s"] <= budget]
        best = within.loc[within["IAE"].idxmin()] if len(within) else None
        gains = {k: best[k] for k in gain_columns if best is not None and k in best and not pd.isna(best[k])}
        rows.append({"law": law, "runs": int((search["law_name"] == law).sum()), "within_budget": len(within),
                     "best_IAE": best["IAE"] if best is not None else math.nan,
                     "its_tv_u_per_s": best["tv_u_per_s"] if best is not None else math.nan,
                     "its_ISE": best["ISE"] if best is not None else math.nan,
                     "gains": ", ".join(f"{k.split('.', 1)[1]}={v:g}" for k, v in gains.items()) or "-"})
    return pd.DataFrame(rows).sort_values("best_IAE", na_position="last")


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
            resume: bool = False, progress: bool = False) -> pd.DataFrame:
    """Every law on T1-T4, then the matched search; each finished run is journalled in out_dir (compare_runs.jsonl,
    search_runs.jsonl), and `resume` runs only the ones missing there."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tables = _tidy(run_settings(table_runs(), BUILTIN_DIR, fmu_dir, workers, progress=progress,
                                journal=out_dir / "compare_runs.jsonl", resume=resume, description="compare: laws"))
    columns = ["table", "law_name", "IAE", "ITAE", "ISE", "tv_u_per_s", "rms_du_dt", "max_abs_u", "overshoot",
               "settling_time_s", "fell", "status", "error"]
    write_csv_atomically(tables[columns].rename(columns={"law_name": "law"}), out_dir / "compare.csv")
    plot_tradeoff(tables, out_dir / "tradeoff.png")
    for table, group in tables.groupby("table"):
        echo(f"Table {table}: " + "; ".join(f"{r.law_name} IAE {r.IAE:.4g} TV {r.tv_u_per_s:.3g}"
                                            + (" (fell)" if r.fell else "") for r in group.itertuples()))
    if not search:
        return tables
    paper_arbfnn = tables[(tables["table"] == 1) & (tables["law_name"] == "ARBFNN-CrSMC")].iloc[0]
    budget = float(paper_arbfnn["tv_u_per_s"])
    results = _tidy(run_settings(search_runs(), BUILTIN_DIR, fmu_dir, workers, progress=progress,
                                 journal=out_dir / "search_runs.jsonl", resume=resume,
                                 description="compare: matched search"))
    write_csv_atomically(results, out_dir / "search_runs.csv")
    best = matched(results, budget)
    write_csv_atomically(best, out_dir / "matched.csv")
    echo(f"\nMatched smoothness on T1: lowest IAE with TV(u)/s <= {budget:.4g} (the paper's ARBFNN gains), "
         f"{len(results)} runs")
    for r in best.itertuples():
        echo(f"  {r.law:>13}: " + (f"IAE {r.best_IAE:.4g} at TV {r.its_tv_u_per_s:.3g} ({r.gains}); "
                                   if not math.isnan(r.best_IAE) else "no gains within the budget; ")
             + f"{r.within_budget}/{r.runs} within budget")
    return tables


