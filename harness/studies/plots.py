"""Pictures of a run: what a user of control software looks at first."""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from hosmc.config.scenario import Scenario


def _label(name: str, unit: str) -> str:
    return f"{name} [{unit}]" if unit else f"{name} [1]"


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
    top.set_ylabel(_label("y", units.get(m.output, "")))
    u = frame[m.control].to_numpy()[1:]  # row 0's u was never applied
    window = 2 * max(1, min(50, len(u) // 200))  # even: a law switching every step averages out
    smooth = pd.Series(u).rolling(window, center=True, min_periods=1).mean().to_numpy()
    bottom.plot(t[1:], u, lw=0.5, alpha=0.35, color="tab:orange", label=f"u = {m.control}")
    bottom.plot(t[1:], smooth, lw=1.2, color="tab:red", label=f"u, moving average of {window} steps")
    driven = [target for source, target in scenario.connections if source == m.control]  # a plant-agnostic u
    bottom.set_ylabel(_label("u", units.get(m.control) or next((units.get(d, "") for d in driven), "")))
    bottom.set_xlabel("t [s]")
    for ax in (top, bottom):
        for d in scenario.disturbances:
            instant = getattr(d.signal, "time_s", None)
            if instant is not None and t[0] <= instant <= t[-1]:
                ax.axvline(instant, color="gray", ls=":", lw=1.0)
                if ax is top:
                    ax.annotate(f"disturbance on {d.target}", (instant, 1.0), xycoords=("data", "axes fraction"),
                                xytext=(3, -12), textcoords="offset points", fontsize=8, color="gray")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    top.set_title(f"{scenario.label}: {scenario.name}", fontsize=10)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png
