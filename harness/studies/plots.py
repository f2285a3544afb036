"""Pictures of a run, and of the matched comparison: what a user of control software looks at first."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from hosmc.config.scenario import Scenario


def axis_label(name: str, unit: str) -> str:
    """An axis label with its unit, or the name alone where none is declared (no "[1]")."""
    return f"{name} [{unit}]" if unit else name


def moving_average(u, steps: int | None = None):
    """u averaged over an even number of steps (a law that switches every step averages out), and the count."""
    window = steps or 2 * max(1, min(50, len(u) // 200))
    return pd.Series(u).rolling(window, center=True, min_periods=1).mean().to_numpy(), window


def mark_instants(axes, instants, t0: float, t1: float) -> None:
    """A dotted line at each (time, what) on every axis, named on the first."""
    for ax in axes:
        for instant, what in instants:
            if t0 <= instant <= t1:
                ax.axvline(instant, color="gray", ls=":", lw=1.0)
                if ax is axes[0]:
                    ax.annotate(what, (instant, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -12),
                                textcoords="offset points", fontsize=8, color="gray")


def disturbance_instants(scenario: Scenario) -> list[tuple[float, str]]:
    """When each of a scenario's disturbances starts, and what it acts on."""
    return [(d.signal.time_s, f"disturbance on {d.target}") for d in scenario.disturbances
            if getattr(d.signal, "time_s", None) is not None]


def overrides_text(scenario: Scenario) -> str:
    """The parameters the command line or the API changed, for a figure's title ("" when none was)."""
    changed = []
    for key in scenario.origins:
        if key.startswith("system.fmus.") and ".parameters." in key:
            instance, name = key[len("system.fmus."):].split(".parameters.", 1)
            changed.append(f"{instance}.{name} = {scenario.fmu(instance).parameters[name]!r}")
    return ("; set " + ", ".join(changed)) if changed else ""


def response_figure(result_csv: Path, scenario: Scenario, units: dict[str, str], out_png: Path) -> Path:
    """y and y_d over t, and u over t (a chattering u as a translucent band under its moving average), with
    every disturbance's instant marked; read from the result file, so any horizon fits in memory."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = scenario.metrics
    header = pd.read_csv(result_csv, nrows=0).columns
    columns = ["time", m.output, m.control] + (["reference.y_d"] if "reference.y_d" in header else [])
    frame = pd.read_csv(result_csv, usecols=columns)
    t = frame["time"].to_numpy()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    top.plot(t, frame[m.output], lw=1.4, label=f"y = {m.output}")
    if "reference.y_d" in frame:
        top.plot(t, frame["reference.y_d"], "--", lw=1.1, label="y_d (reference)")
    top.set_ylabel(axis_label("y", units.get(m.output, "")))
    u = frame[m.control].to_numpy()[1:]  # row 0's u was never applied
    smooth, window = moving_average(u)
    bottom.plot(t[1:], u, lw=0.5, alpha=0.35, color="tab:orange", label=f"u = {m.control}")
    bottom.plot(t[1:], smooth, lw=1.2, color="tab:red", label=f"u, moving average of {window} steps")
    driven = [target for source, target in scenario.connections if source == m.control]  # a plant-agnostic u
    bottom.set_ylabel(axis_label("u", units.get(m.control) or next((units.get(d, "") for d in driven), "")))
    bottom.set_xlabel("t [s]")
    mark_instants([top, bottom], disturbance_instants(scenario), t[0], t[-1])
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    top.set_title(f"{scenario.label}: {scenario.name}{overrides_text(scenario)}", fontsize=10)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png



def matched_panels(per_seed: pd.DataFrame, table: pd.DataFrame) -> list[dict]:
    """What matched_figure draws, per task and noise level: the laws with a winner, ordered by median best IAE,
    each with its seeds' best IAE and whether each winner holds at 2 ms over 30 s."""
    if "task" not in per_seed:
        per_seed, table = per_seed.assign(task="T1"), table.assign(task="T1")
    panels = []
    for task, level in table[["task", "noise_std_rad"]].drop_duplicates().itertuples(index=False):
        rows = table[(table["task"] == task) & (table["noise_std_rad"] == level) & (table["seeds_within_budget"] > 0)]
        laws = []
        for r in rows.sort_values(["IAE_median", "law"]).itertuples():
            seeds = per_seed[(per_seed["task"] == task) & (per_seed["noise_std_rad"] == level) &
                             (per_seed["law"] == r.law) & (per_seed["best_trial"] >= 0)]
            held = [bool(h) for h in seeds["stable_30s_2ms"].fillna(False)] if "stable_30s_2ms" in seeds else \
                [False] * len(seeds)
            laws.append({"law": r.law, "IAE": seeds["IAE"].tolist(), "held_2ms": held,
                         "median": r.IAE_median, "ci": (r.IAE_median_ci_low, r.IAE_median_ci_high)})
        budget = float(table[(table["task"] == task) & (table["noise_std_rad"] == level)]["budget_tv_u_per_s"].iloc[0])
        panels.append({"task": task, "noise_std_rad": level, "budget_tv_u_per_s": budget, "laws": laws})
    return panels


def matched_figure(per_seed: pd.DataFrame, table: pd.DataFrame, out_png: Path) -> Path:
    """The matched comparison at a glance (matched.png): per task and noise level, each law's best IAE of every
    tuner seed (filled: its winner holds at 2 ms over 30 s; hollow: it does not), the median's bootstrap interval
    as a bar, the laws ordered by median. Why: a ranking of medians hides how far the seeds spread."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = matched_panels(per_seed, table)
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels) + 1.5, 5.2), squeeze=False)
    for ax, panel in zip(axes[0], panels):
        for i, law in enumerate(panel["laws"]):
            ax.scatter([i] * len(law["IAE"]), law["IAE"], s=28, edgecolors="C0", zorder=3,
                       facecolors=["C0" if h else "none" for h in law["held_2ms"]])
            ax.plot([i, i], list(law["ci"]), color="0.4", lw=4, alpha=0.5)
            ax.scatter([i], [law["median"]], marker="_", s=300, color="black", zorder=4)
        ax.set_xticks(range(len(panel["laws"])), [law["law"] for law in panel["laws"]], rotation=60, ha="right",
                      fontsize=8)
        ax.set_yscale("log")
        ax.set_title(f"{panel['task']}, noise {panel['noise_std_rad']:g}: budget TV(u)/s "
                     f"{panel['budget_tv_u_per_s']:.3g}", fontsize=9)
        ax.grid(alpha=0.3, which="both", axis="y")
    axes[0][0].set_ylabel("best IAE of a tuner seed (filled: holds at 2 ms over 30 s)")
    fig.suptitle("matched comparison: every law tuned alike, one dot per seed, the median and its 95 % interval")
    fig.tight_layout()
    fig.savefig(out_png, dpi=100)
    plt.close(fig)
    return out_png
