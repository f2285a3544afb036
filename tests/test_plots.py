"""The figures' words: units where declared (never "[1]"), the options a run was changed by in its title,
disturbance instants."""
from hosmc.api import with_changes
from hosmc.cli import CLI_NAMES
from hosmc.config.scenario import load_scenario
from hosmc.studies.plots import axis_label, disturbance_instants, overrides_text


def test_an_axis_without_a_unit_has_no_brackets():
    assert axis_label("u", "") == "u" and axis_label("theta", "rad") == "theta [rad]"


def test_a_title_names_what_the_command_line_set():
    base = load_scenario("T1_arbfnn")
    assert overrides_text(base) == ""
    changed = with_changes(base, {"controller.k_2": 300.0, "plant.theta_0_rad": 0.2}, names=CLI_NAMES,
                           where="(command line)")
    assert overrides_text(changed) == "; set controller.k_2 = 300.0, plant.theta_0_rad = 0.2"


def test_the_disturbance_instants_of_a_scenario():
    assert disturbance_instants(load_scenario("T1_arbfnn")) == [(2.5, "disturbance on plant.tau_d")]


def test_the_matched_figure_orders_each_panels_laws_by_median_and_marks_the_seeds_that_hold(tmp_path):
    import pandas as pd

    from hosmc.studies.matched import summarize
    from hosmc.studies.plots import matched_figure, matched_panels

    rows = [{"task": task, "law": law, "noise_std_rad": 0.0, "seed": seed, "trials": 4, "budget_tv_u_per_s": budget,
             "best_trial": 1, "IAE": scale * (1 + seed / 10), "search_wall_s": 1.0, "stable_30s_1ms": True,
             "stable_30s_2ms": seed != 0}
            for task, budget in (("T1", 9.0), ("duffing", 8.0)) for law, scale in (("ESO-STA", 2.0), ("PID", 1.0))
            for seed in range(3)]
    per_seed = pd.DataFrame(rows)
    table = summarize(per_seed)
    panels = matched_panels(per_seed, table)
    assert [(p["task"], p["budget_tv_u_per_s"]) for p in panels] == [("T1", 9.0), ("duffing", 8.0)]
    assert [law["law"] for law in panels[0]["laws"]] == ["PID", "ESO-STA"]  # the lower median first
    assert panels[1]["laws"][1]["IAE"] == [2.0, 2.2, 2.4] and panels[1]["laws"][1]["held_2ms"] == [False, True, True]
    assert matched_figure(per_seed, table, tmp_path / "m.png").stat().st_size > 10_000
