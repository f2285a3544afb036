"""`hosmc reproduce`: the paper's four scenarios for the three controllers, Tables 1-4 beside the paper's,
a verdict on orderings and ratios, tables.csv and one PNG per scenario (the paper's Figs. 2-7)."""
from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from hosmc.api import with_changes
from hosmc.config.scenario import load_scenario
from hosmc.progress import bar
from hosmc.runner import run_scenario
from hosmc.studies.compare import VARIANTS
from hosmc.studies.metrics import scored
from hosmc.studies.paper import PAPER_METRICS, PAPER_TABLES
from hosmc.studies.plots import disturbance_instants, mark_instants, moving_average

CONTROLLERS = ("pid", "drsmc", "arbfnn")  # built-in scenario suffixes, in the paper's row order
CHATTERING_RATIO_REQUIRED = 100.0
TABLE_COLUMNS = ["table", "algorithm", "ITAE", "IAE", "ISE", "tv_u_per_s", "rms_du_dt", "max_abs_u", "overshoot",
                 "settling_time_s", "final_offset", "settled", "step_s", "horizon_s", "completed"]
# shown beside the paper's law where it does not settle: the variant that does (fmu_src/README.md, zeta)
SETTLING_VARIANT = ("ARBFNN-zeta", VARIANTS["ARBFNN-zeta"])


def run_table(table: int, fmu_dir: Path, progress=None) -> tuple[list[dict], dict]:
    """The three runs of one table: their metric rows and their result frames by label."""
    rows, frames = [], {}
    for controller in CONTROLLERS:
        scenario = load_scenario(f"T{table}_{controller}")
        row, frame = run_row(scenario, fmu_dir)
        if progress is not None:
            progress.update()
        rows.append({"table": table, "algorithm": scenario.label, **row})
        frames[scenario.label] = (frame, scenario.metrics)
    return rows, frames


def run_row(scenario, fmu_dir: Path) -> tuple[dict, pd.DataFrame]:
    """One run as a table row: every metric, the error at the horizon (signed, in the output's unit), whether
    it ends inside the metrics' settling band and stays there, step, horizon, completed (and the error)."""
    result = run_scenario(scenario, fmu_dir)
    frame, m = result.frame, scenario.metrics
    row = {"final_offset": math.nan, "settled": False, **{k: math.nan for k in TABLE_COLUMNS[2:10]}}
    if len(frame) > 1:
        row.update(scored(frame, m))
        error = frame[m.output] - (frame["reference.y_d"] if "reference.y_d" in frame else 0.0)
        row.update(final_offset=float(error.iloc[-1]), settled=bool(math.isfinite(row["settling_time_s"])))
    row.update(step_s=scenario.run.step_size_s, horizon_s=scenario.run.horizon_s, completed=result.completed)
    if not result.completed:
        row["error"] = str(result.failure)
    return row, frame


def honest_lines(rows: list[dict]) -> list[str]:
    """Besides the orderings: where each controller ends, and whether it settles by the horizon."""
    return [f"  {r['algorithm']}: final offset {r['final_offset']:+.4g}, "
            + (f"settles (in band from t = {r['settling_time_s']:.3g} s)" if r["settled"] else
               "does NOT settle within the band by the horizon") for r in rows]


def verdict(table: int, rows: list[dict]) -> list[str]:
    """Does the paper's ordering (ARBFNN < DrSMC < PID) hold, how do the ratios compare, is chattering gone?"""
    ours = {r["algorithm"]: r for r in rows}
    paper = PAPER_TABLES[table]
    labels = list(paper)  # PID, DrSMC, ARBFNN
    lines = []
    for i, metric in enumerate(PAPER_METRICS):
        paper_order = sorted(labels, key=lambda a: paper[a][i])
        our_order = sorted(labels, key=lambda a: ours[a][metric])
        same = "holds" if paper_order == our_order else "DIFFERS"
        ratios = ", ".join(f"{a}/{labels[2]} ours {ours[a][metric] / ours[labels[2]][metric]:.3g} "
                           f"paper {paper[a][i] / paper[labels[2]][i]:.3g}" for a in labels[:2])
        lines.append(f"  {metric}: ordering {' < '.join(our_order)} ({same}; paper: {' < '.join(paper_order)}); "
                     f"ratios {ratios}")
    ratio = ours[labels[1]]["tv_u_per_s"] / max(ours[labels[2]]["tv_u_per_s"], 1e-300)
    ok = "meets" if ratio >= CHATTERING_RATIO_REQUIRED else "FAILS"
    lines.append(f"  chattering: TV(u)/s {labels[1]} / {labels[2]} = {ratio:.3g} ({ok} the required >= "
                 f"{CHATTERING_RATIO_REQUIRED:g})")
    return lines


def format_table(table: int, rows: list[dict]) -> str:
    paper = PAPER_TABLES[table]
    head = (f"Table {table}  (ours: time integrals over {rows[0]['horizon_s']:g} s at h = {rows[0]['step_s']:g} s; "
            f"paper: as printed, not comparable in absolute terms)")
    lines = [head, f"  {'algorithm':<14}{'ITAE':>10}{'IAE':>10}{'ISE':>11} |{'paper ITAE':>11}{'IAE':>10}"
                   f"{'ISE':>10} |{'TV(u)/s':>11}{'max|u|':>9}"]
    for r in rows:
        p = paper[r["algorithm"]]
        lines.append(f"  {r['algorithm']:<14}{r['ITAE']:>10.4f}{r['IAE']:>10.4f}{r['ISE']:>11.6f} |{p[0]:>11.4f}"
                     f"{p[1]:>10.4f}{p[2]:>10.4f} |{r['tv_u_per_s']:>11.4g}{r['max_abs_u']:>9.1f}"
                     + ("" if r["completed"] else "  (stopped early)"))
    return "\n".join(lines)


FIGURE_TASKS = {1: "setpoint_r2", 2: "tracking_r2", 3: "setpoint_r3", 4: "tracking_r3"}


def figure_name(table: int) -> str:
    """What a table's figure shows, in its name: table1_setpoint_r2.png ... table4_tracking_r3.png."""
    return f"table{table}_{FIGURE_TASKS[table]}.png"


def plot_table(table: int, frames: dict, path: Path, instants=()) -> None:
    """The table's runs: y and u of each law (a switching law's u as its moving average over a faint band),
    the disturbance's instant marked (`instants`: (time, what))."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_y, ax_u) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    colours = dict(zip(frames, plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    for label, (frame, m) in frames.items():
        ax_y.plot(frame["time"], frame[m.output], label=label, lw=1.0, color=colours[label])
    travel = {label: frame[m.control].diff().abs().sum() for label, (frame, m) in frames.items()}
    switching = [k for k in frames if travel[k] >= 100 * min(travel.values())]
    for label in sorted(frames, key=travel.get, reverse=True):  # the most chattering first, at the back
        frame, m = frames[label]
        t, u = frame["time"].iloc[1:].to_numpy(), frame[m.control].iloc[1:].to_numpy()  # row 0's u: never applied
        if label in switching:  # its raw u is a band: a faint one behind, its moving average drawn as its curve
            smooth, window = moving_average(u, 100)
            ax_u.plot(t, u, lw=0.4, color=colours[label], alpha=0.12, zorder=1)
            ax_u.plot(t, smooth, lw=1.0, color=colours[label], zorder=2, label=f"{label} (moving average of "
                      f"{window} steps; raw: the faint band)")
        else:
            ax_u.plot(t, u, lw=0.8, color=colours[label], zorder=3, label=label)
    smooth = [frames[k][0][frames[k][1].control].iloc[1:] for k in frames if k not in switching]
    if switching and smooth:  # scale to the continuous laws; the switching one's band runs off the axis
        low, high = min(u.min() for u in smooth), max(u.max() for u in smooth)
        pad = 0.15 * (high - low or 1.0)
        ax_u.set_ylim(low - pad, high + pad)
    ax_u.legend(loc="upper right", fontsize=8)
    first = next(iter(frames.values()))
    ax_y.plot(first[0]["time"], first[0]["reference.y_d"], "k--", lw=0.8, label="reference")
    mark_instants([ax_y, ax_u], instants, first[0]["time"].iloc[0], first[0]["time"].iloc[-1])
    ax_y.set_ylabel("theta [rad]")
    ax_u.set_ylabel("u = F [N]")
    ax_u.set_xlabel("t [s]")
    ax_y.set_title(f"Table {table} scenario ({FIGURE_TASKS[table].replace('_', ', ')}): pendulum angle and control")
    ax_y.legend(loc="upper right", fontsize=8)
    ax_y.grid(alpha=0.3)
    ax_u.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def reproduce(out_dir: Path, fmu_dir: Path | None = None, tables=(1, 2, 3, 4), plots: bool = True,
              echo=print, progress: bool = False) -> pd.DataFrame:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if fmu_dir is None:
        from hosmc.api import default_fmu_dir

        fmu_dir = default_fmu_dir()
    fmu_dir = Path(fmu_dir)
    all_rows = []
    runs = bar(len(tables) * len(CONTROLLERS), "reproduce", progress)
    for table in tables:
        rows, frames = run_table(table, fmu_dir, runs)
        all_rows += rows
        echo(format_table(table, rows))
        if all(r["completed"] for r in rows):
            for line in verdict(table, rows) + honest_lines(rows):
                echo(line)
            paper_law = rows[-1]
            if not paper_law["settled"]:
                name, changes = SETTLING_VARIANT
                variant = run_row(with_changes(load_scenario(f"T{table}_arbfnn"), changes), fmu_dir)[0]
                echo(f"  {name} ({', '.join(f'{k.split(chr(46))[1]} = {v:g}' for k, v in changes.items())}): final "
                     f"offset {variant['final_offset']:+.4g}, IAE {variant['IAE']:.4g}, TV(u)/s "
                     f"{variant['tv_u_per_s']:.4g}, " + ("settles" if variant["settled"] else "does not settle either")
                     + " (why: docs/results.md, 'Known deviations')")
                all_rows.append({"table": table, "algorithm": name, **variant})
        else:
            for r in rows:
                if not r["completed"]:
                    echo(f"  {r['algorithm']} stopped early: {r['error']}")
        if plots:
            plot_table(table, frames, out_dir / figure_name(table),
                       disturbance_instants(load_scenario(f"T{table}_{CONTROLLERS[0]}")))
        echo("")
    frame = pd.DataFrame(all_rows)
    frame[[c for c in TABLE_COLUMNS if c in frame] + [c for c in frame if c not in TABLE_COLUMNS]].to_csv(
        out_dir / "tables.csv", index=False)
    echo(f"wrote {out_dir / 'tables.csv'}" + ("".join(f", {figure_name(t)}" for t in tables) if plots else ""))
    return frame
