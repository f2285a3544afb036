"""`hosmc tune`: search spaces, trial 0 = the scenario's own gains, reproducible with a seed whatever the
workers, failed trials recorded and never the best, best.toml runnable; the TOML writer round-trips."""
from __future__ import annotations

import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hosmc.config.scenario import BUILTIN_DIR, load_scenario
from hosmc.config.toml_writer import dumps
from hosmc.errors import ScenarioError
from hosmc.fmu_src.parameters import LAW_ARBFNN, LAW_ESO_STA, LAW_PID, surface_coefficients
from hosmc.studies.tune import _best, _status, equivalent_pole, law_space, setup, tune


def test_every_law_has_a_log_space_and_the_surface_is_one_pole():
    for law in range(1, 7):
        space = law_space(law, 2)
        assert space and all(0 < lo < hi for lo, hi in space.values())
    assert "surface_pole" in law_space(LAW_ARBFNN, 3) and {"k_1", "k_2", "k_3"} <= set(law_space(LAW_ARBFNN, 3))
    assert "surface_pole" not in law_space(LAW_PID, 2) and "eso_bandwidth" in law_space(LAW_ESO_STA, 1)
    eso = law_space(LAW_ESO_STA, 1)  # issue 28: no integral surface, and no bandwidth that rings at 2 ms
    assert "lambda_0" in eso and "surface_pole" not in eso and eso["eso_bandwidth"][1] * 0.002 <= 1.0
    assert "surface_pole" in law_space(LAW_ESO_STA, 1, {"surface_pole": 2.0})  # the pole overrides lambda_0


def test_the_equivalent_pole_reproduces_a_pole_placed_surface():
    for n in (1, 2, 3):
        lambdas, lambda_i = surface_coefficients({"surface_pole": 2.5}, n)
        values = {"lambda_I": lambda_i, **{f"lambda_{i}": v for i, v in enumerate(lambdas)}}
        assert equivalent_pole(values, n) == pytest.approx(2.5)


def test_the_space_holds_the_scenarios_own_values(tmp_path):
    text = (BUILTIN_DIR / "T1_arbfnn.toml").read_text().replace("k_1 = 100.0", "k_1 = 9000.0")
    (tmp_path / "s.toml").write_text(text)
    plan = setup(tmp_path / "s.toml")
    assert plan.own["k_1"] == 9000.0 and plan.space["k_1"][1] == 9000.0
    assert plan.own["surface_pole"] == pytest.approx(1.0)  # lambda_I = 1 = p^2


def test_params_picks_parameters_and_refuses_others_by_name():
    plan = setup("T1_arbfnn", ["k_2", "gamma_g"])
    assert list(plan.space) == ["k_2", "gamma_g"] and plan.space["gamma_g"] == pytest.approx((0.075, 7.5))
    for bad in (["law"], ["no_such"], ["rbf_width"]):
        with pytest.raises(ScenarioError) as err:
            setup("T1_arbfnn", bad)
        assert err.value.key == "--params" and bad[0] in str(err.value)


def test_only_an_ok_trial_within_the_budget_can_be_the_best():
    rows = [{"status": "ok", "fell": False, "IAE": 0.3, "tv_u_per_s": 5.0},
            {"status": "ok", "fell": False, "IAE": 0.1, "tv_u_per_s": 9.0},
            {"status": "ok", "fell": True, "IAE": 0.01, "tv_u_per_s": 1.0},
            {"status": "failed", "fell": False, "IAE": math.nan, "tv_u_per_s": math.nan},
            {"status": "ok", "fell": False, "IAE": math.nan, "tv_u_per_s": 1.0}]
    assert [_status(r, "IAE", 8.0) for r in rows] == ["ok", "over_budget", "fell", "failed", "failed"]
    table = [{"trial": i, "status": _status(r, "IAE", 8.0), "objective": r["IAE"]} for i, r in enumerate(rows)]
    assert _best(table)["trial"] == 0


def test_the_toml_writer_round_trips_every_builtin_scenario():
    for path in sorted(BUILTIN_DIR.glob("*.toml")):
        data = tomllib.loads(path.read_text())
        assert tomllib.loads(dumps(data, "a header\nof two lines")) == data
    odd = {"a b": {"x[1]": 1.5, "s": 'quote " and \\ back', "l": [1, 2.5, "z"], "t": True}, "arr": [{"k": 1}, {"k": 2}]}
    assert tomllib.loads(dumps(odd)) == odd


def _comparable(table: pd.DataFrame) -> pd.DataFrame:
    return table.drop(columns=["wall_time_s"]).reset_index(drop=True)


@pytest.mark.integration
def test_tune_beats_the_own_gains_on_the_second_plant_reproducibly_whatever_the_workers(fmu_dir, tmp_path):
    one = tune("duffing_arbfnn", tmp_path / "one", fmu_dir, trials=8, batch=4, workers=1, seed=3, plots=False)
    two = tune("duffing_arbfnn", tmp_path / "two", fmu_dir, trials=8, batch=4, workers=2, seed=3, plots=False)
    pd.testing.assert_frame_equal(_comparable(one), _comparable(two))
    own = load_scenario("duffing_arbfnn").fmu("controller").parameters
    assert one.loc[0, "k_1"] == own.get("k_1", 100.0) and one.loc[0, "status"] == "ok"  # trial 0: the own gains
    best = one[one["status"] == "ok"].sort_values("objective").iloc[0]
    assert best["trial"] != 0 and best["objective"] < 0.5 * one.loc[0, "objective"]
    assert best["tv_u_per_s"] <= one.loc[0, "tv_u_per_s"]  # the default budget: no rougher than the start
    written = tomllib.loads((tmp_path / "one" / "best.toml").read_text())
    gains = written["system"]["fmus"]["controller"]["parameters"]
    assert gains["surface_pole"] == pytest.approx(best["surface_pole"]) and gains["k_2"] == pytest.approx(best["k_2"])
    journal = (tmp_path / "one" / "trials.jsonl").read_text().splitlines()
    assert len(journal) == 8


@pytest.mark.integration
def test_failed_trials_are_recorded_with_their_error_and_never_best(fmu_dir, tmp_path):
    """g_0 searched over [0.6, 60] while g_min = 5, g_max = 10: most trials are refused by the FMU."""
    text = (BUILTIN_DIR / "duffing_arbfnn.toml").read_text().replace("\ng_0 = 0.8\n", "\ng_0 = 6.0\ng_min = 5.0\n")
    (tmp_path / "s.toml").write_text(text)
    table = tune(tmp_path / "s.toml", tmp_path / "out", fmu_dir, trials=8, batch=4, workers=2,
                 params=["g_0"], plots=False)
    failed = table[table["status"] == "failed"]
    assert len(failed) >= 1 and failed["error"].str.contains("g_0").all()
    assert (table.loc[table["status"] == "ok", "g_0"].between(5.0, 10.0)).all()
    recorded = pd.read_csv(tmp_path / "out" / "trials.csv")
    assert len(recorded) == 8 and set(recorded["status"]) == set(table["status"])


@pytest.mark.integration
def test_the_cli_writes_every_file_and_best_toml_runs(fmu_dir, tmp_path):
    out = tmp_path / "t"
    done = subprocess.run([sys.executable, "-m", "hosmc", "tune", "duffing_arbfnn", "--out", str(out), "--trials",
                           "4", "--batch", "2", "--fmu-dir", str(fmu_dir), "--no-progress"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "start (trial 0)" in done.stdout and "best (trial" in done.stdout
    for name in ("trials.csv", "best.toml", "convergence.png", "response.png"):
        assert (out / name).stat().st_size > 0
    run = subprocess.run([sys.executable, "-m", "hosmc", "run", str(out / "best.toml"), "--out", str(tmp_path / "r"),
                          "--fmu-dir", str(fmu_dir)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr


def test_bad_options_are_refused_by_name(fmu_dir, tmp_path):
    for kwargs, key in (({"objective": "RMS"}, "--objective"), ({"trials": 0}, "--trials"),
                        ({"budget_tv": -1.0}, "--budget-tv")):
        with pytest.raises(ScenarioError) as err:
            tune("duffing_arbfnn", tmp_path, fmu_dir, **kwargs)
        assert err.value.key == key
    with pytest.raises(ScenarioError) as err:
        setup(BUILTIN_DIR.parent / "no_such.toml")
    assert "no_such" in str(err.value)


def test_a_scenario_without_the_controller_is_refused(tmp_path):
    (tmp_path / "p.toml").write_text('[system.fmus.plant]\nfmu = "Duffing"\n[metrics]\noutput = "plant.x"\n'
                                     'control = "plant.v"\n')
    with pytest.raises(ScenarioError) as err:
        setup(Path(tmp_path / "p.toml"))
    assert "ArbfnnHosmc" in str(err.value)


@pytest.mark.integration
def test_the_matched_comparison_gives_every_law_the_same_effort_and_budget(fmu_dir, tmp_path):
    from hosmc.studies.matched import RERUNS, matched_comparison

    matched_comparison(tmp_path, fmu_dir, trials=3, seeds=2, contenders=["ARBFNN-projection", "ESO-STA"],
                       levels=(0.0, 1e-3), montecarlo_samples=2, echo=lambda *a: None)
    recorded = pd.read_csv(tmp_path / "matched_seeds.csv")
    assert len(recorded) == 8 and set(recorded["noise_std_rad"]) == {0.0, 1e-3} and set(recorded["seed"]) == {0, 1}
    assert (recorded["trials"] == 3).all() and recorded["search_space"].str.contains("surface_pole|lambda_0").all()
    for _, level in recorded.groupby("noise_std_rad"):
        assert level["budget_tv_u_per_s"].nunique() == 1  # the same budget for every law and seed at a level
    noisy = recorded[recorded["noise_std_rad"] > 0]["budget_tv_u_per_s"].iloc[0]
    assert noisy > recorded[recorded["noise_std_rad"] == 0]["budget_tv_u_per_s"].iloc[0]  # noise roughens u
    searched = {}
    for law, level, seed in zip(recorded["law"], recorded["noise_std_rad"], recorded["seed"]):
        trials = pd.read_csv(tmp_path / "matched" / "T1" / f"noise{level:g}" / law / f"seed{seed}" / "trials.csv")
        assert len(trials) == 3  # every seed's trials recorded
        searched[(law, level, seed)] = trials.iloc[1:].drop(columns=[c for c in trials if "wall" in c]).round(12)
    assert not searched[("ESO-STA", 0.0, 0)].equals(searched[("ESO-STA", 0.0, 1)])  # another seed, other trials
    ok = recorded[recorded["best_trial"] >= 0]
    assert ok[["IAE", "tv_u_per_s"]].notna().all().all() and (ok["tv_u_per_s"] <= ok["budget_tv_u_per_s"]).all()
    assert all(key in recorded for key in RERUNS)
    table = pd.read_csv(tmp_path / "matched.csv")
    assert len(table) == 4 and (table["seeds"] == 2).all() and all(key in table for key in RERUNS)
    assert (tmp_path / "matched.png").stat().st_size > 10_000
    reference = table[table["law"] == "ESO-STA"]
    assert (reference["verdict"] == "the reference").all() and (reference["ratio_to_reference"] == 1.0).all()
    for r in table[table["law"] != "ESO-STA"].itertuples():  # the verdict the seeds within the budget allow
        ref = reference[reference["noise_std_rad"] == r.noise_std_rad].iloc[0]
        if min(r.seeds_within_budget, ref["seeds_within_budget"]) == 0:
            assert r.verdict.endswith("found nothing within the budget")
        elif min(r.seeds_within_budget, ref["seeds_within_budget"]) < 2:
            assert r.verdict == "too few seeds to compare ARBFNN-projection with ESO-STA"
        else:
            assert r.verdict in ("ARBFNN-projection beats ESO-STA", "ESO-STA beats ARBFNN-projection",
                                 "no difference detected at this effort")
            assert r.ratio_ci_low <= r.ratio_to_reference <= r.ratio_ci_high
    noise = tomllib.loads((tmp_path / "matched" / "T1" / "noise0.001" / "scenarios" / "ESO-STA_noise0.001.toml")
                          .read_text())
    assert [n["std"] for n in noise["events"]["noise"]] == [1e-3, 1e-2]
    curve = pd.read_csv(tmp_path / "matched_convergence.csv")
    assert len(curve) == 2 * 2 * 3 and set(curve["trial"]) == {0, 1, 2}  # law x level x trial
    for (law, level), c in curve.groupby(["law", "noise_std_rad"]):
        best = c.sort_values("trial")["min"].dropna().to_numpy()
        assert (np.diff(best) <= 0).all()  # the best so far never gets worse
        seeds_best = recorded[(recorded["law"] == law) & (recorded["noise_std_rad"] == level)]["IAE"].min()
        assert math.isnan(seeds_best) or c[c["trial"] == 2]["min"].iloc[0] == pytest.approx(seeds_best)


@pytest.mark.integration
def test_the_matched_tables_do_not_depend_on_the_number_of_workers(fmu_dir, tmp_path):
    from hosmc.studies.matched import matched_comparison

    kwargs = dict(trials=3, seeds=2, contenders=["PID", "ESO-STA"], levels=(0.0,), montecarlo_samples=0,
                  echo=lambda *a: None)
    tables = [matched_comparison(tmp_path / f"w{w}", fmu_dir, workers=w, **kwargs) for w in (1, 2)]
    seeds = [pd.read_csv(tmp_path / f"w{w}" / "matched_seeds.csv") for w in (1, 2)]
    keep = lambda t: t[[c for c in t if not c.endswith("_wall_s")]]  # noqa: E731
    pd.testing.assert_frame_equal(keep(tables[0]), keep(tables[1]))
    pd.testing.assert_frame_equal(keep(seeds[0]), keep(seeds[1]))


@pytest.mark.integration
def test_tune_refuses_a_parameter_the_law_does_not_use_and_a_start_that_gives_no_budget(fmu_dir, tmp_path, capsys):
    """Issue 29 lows: `--params kp` on the ARBFNN law ran 40 trials of a gain it ignores; a trial 0 that
    failed made the budget infinite, silently."""
    from hosmc.cli import main

    assert main(["tune", "T1_arbfnn", "--out", str(tmp_path / "kp"), "--params", "kp", "--trials", "2",
                 "--fmu-dir", str(fmu_dir), "--no-plots", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "kp is a parameter of the PID law" in err and not (tmp_path / "kp" / "trials.jsonl").exists()
    falling = tmp_path / "falls.toml"
    text = (Path(BUILTIN_DIR) / "T1_pid.toml").read_text()
    falling.write_text(text.replace("kp = 100.0", "kp = 1.0").replace("kd = 100.0", "kd = 1.0"))  # too weak: it falls
    assert main(["tune", str(falling), "--out", str(tmp_path / "f"), "--trials", "3", "--workers", "1",
                 "--fmu-dir", str(fmu_dir), "--no-plots", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--budget-tv" in err and "trial 0" in err and len(err.strip().splitlines()) == 1


@pytest.mark.integration
def test_the_matched_comparison_on_other_tasks_keeps_each_tasks_budget_and_scenario(fmu_dir, tmp_path):
    """Issue 28: a conclusion that is not one plant's. The tracking task T2 and the Duffing plant start from
    their own scenario files and budgets; a contender with no scenario of its kind there (PID on Duffing)
    sits the task out instead of running on another plant."""
    from hosmc.studies.matched import matched_comparison

    said = []
    table = matched_comparison(tmp_path, fmu_dir, trials=2, seeds=1, contenders=["PID", "ESO-STA"], levels=(0.0,),
                               montecarlo_samples=0, tasks=("T2", "duffing"), echo=said.append)
    recorded = pd.read_csv(tmp_path / "matched_seeds.csv")
    assert set(zip(recorded["task"], recorded["law"])) == {("T2", "PID"), ("T2", "ESO-STA"), ("duffing", "ESO-STA")}
    assert any("PID" in line and "no duffing scenario" in line for line in said)
    assert recorded.groupby("task")["budget_tv_u_per_s"].nunique().eq(1).all()
    assert recorded.groupby("task")["budget_tv_u_per_s"].first().nunique() == 2  # each task its own budget
    duffing = tomllib.loads((tmp_path / "matched" / "duffing" / "noise0" / "scenarios" / "ESO-STA_noise0.toml")
                            .read_text())
    assert duffing["system"]["fmus"]["plant"]["fmu"] == "Duffing"
    assert duffing["system"]["fmus"]["controller"]["parameters"]["law"] == "ESO-STA"
    assert (tmp_path / "matched" / "T2" / "noise0" / "PID" / "seed0" / "trials.csv").is_file()
    assert list(table["task"]) == ["T2", "T2", "duffing"] and list(table.columns[:2]) == ["task", "law"]
    assert set(pd.read_csv(tmp_path / "matched_convergence.csv")["task"]) == {"T2", "duffing"}


def test_compare_refuses_an_unknown_task_or_law_and_adds_the_reference(capsys):
    from hosmc.cli import main
    from hosmc.studies.matched import checked_choice

    assert main(["compare", "--tasks", "T1,T9", "--out", "unused"]) == 2
    assert "--tasks: no 'T9'; one of T1, T2, T3, duffing" in capsys.readouterr().err
    assert main(["compare", "--laws", "PID,Foo", "--out", "unused"]) == 2
    assert "--laws: no 'Foo'" in capsys.readouterr().err
    assert checked_choice(["T2", "T2"], ["PID"]) == (("T2",), ["PID", "ESO-STA"])
    assert checked_choice(["T1"], None) == (("T1",), None)


@pytest.mark.integration
def test_tune_starts_from_a_scenario_with_a_gain_of_zero(fmu_dir, tmp_path):
    """Issue 28's T3 study stopped in optuna: T3's k_1 = 0 cannot be told on a log-scaled range. Trial 0 runs
    the scenario unchanged and records k_1 = 0; the sampler is told the range's low end."""
    from hosmc.studies.tune import tune

    table = tune("T3_arbfnn", tmp_path, fmu_dir, trials=3, batch=2, workers=1, plots=False)
    assert len(table) == 3 and table.loc[table["trial"] == 0, "k_1"].iloc[0] == 0.0
    assert (table.loc[table["trial"] > 0, "k_1"] >= table.attrs["space"]["k_1"][0]).all()
    assert table.loc[table["trial"] == 0, "IAE"].iloc[0] == pytest.approx(1.3412, abs=1e-4)  # the paper's T3 run
