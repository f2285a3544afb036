"""Studies resume everything and never lose a journal (issue 29, M10 and its lows): a tuning resumed after a
kill runs none of its trials twice and ends with the uninterrupted run's trials; a journal is never truncated
without --overwrite; a resume without a journal says so; the reader is strict."""
import json
import re
from pathlib import Path

import pandas as pd
import pytest

from hosmc.cli import main
from hosmc.errors import ScenarioError
from hosmc.studies.journal import Journal

ROOT = Path(__file__).resolve().parent.parent
SHORT = ROOT / "tests" / "sweeps" / "short_arbfnn.toml"


def _row(run: int) -> str:
    return json.dumps({"run": run, "IAE": 0.5, "status": "ok"})


def test_a_journal_is_not_emptied_without_overwrite(tmp_path):
    path = tmp_path / "runs.jsonl"
    path.write_text(_row(0) + "\n")
    with pytest.raises(ScenarioError, match="--resume .*--overwrite"):
        Journal(path, resume=False)
    assert path.read_text() == _row(0) + "\n"
    Journal(path, resume=False, overwrite=True)
    assert path.read_text() == ""
    with pytest.raises(ScenarioError, match="no study to resume"):
        Journal(tmp_path / "none.jsonl", resume=True)


def test_the_reader_drops_a_cut_last_line_and_refuses_a_damaged_one(tmp_path, capsys):
    path = tmp_path / "runs.jsonl"
    path.write_text(_row(0) + "\n" + _row(1) + "\n" + '{"run": 2, "IA')  # a kill while writing run 2
    journal = Journal(path, resume=True)
    assert sorted(journal.done) == [0, 1] and "line 3 was cut short" in capsys.readouterr().err
    journal.add({"run": 2, "IAE": 0.25, "status": "ok"})  # the next row starts on its own line
    assert sorted(Journal(path, resume=True).done) == [0, 1, 2]
    for bad, why in [('{"run": 1, "IAE": NaN}', "strict JSON"), ('{"IAE": 0.5}', "integer `run`"),
                     ("[1, 2]", "integer `run`"), ('{"run": true}', "integer `run`")]:
        path.write_text(_row(0) + "\n" + bad + "\n" + _row(2) + "\n")
        with pytest.raises(ScenarioError) as err:
            Journal(path, resume=True)
        assert err.value.key == "line 2" and why in err.value.message, bad


@pytest.mark.integration
def test_a_sweep_rerun_into_its_folder_is_refused_and_a_resume_needs_a_journal(tmp_path, fmu_dir, capsys):
    small = ROOT / "tests" / "sweeps" / "small.toml"
    out = tmp_path / "s"
    assert main(["sweep", str(small), "--out", str(out), "--fmu-dir", str(fmu_dir), "--workers", "1",
                 "--no-progress"]) == 0
    kept = (out / "runs.jsonl").read_text()
    capsys.readouterr()
    assert main(["sweep", str(small), "--out", str(out), "--fmu-dir", str(fmu_dir), "--workers", "1",
                 "--no-progress"]) == 2
    assert "--overwrite" in capsys.readouterr().err and (out / "runs.jsonl").read_text() == kept
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["sweep", str(small), "--resume", str(empty), "--fmu-dir", str(fmu_dir), "--workers", "1",
                 "--no-progress"]) == 2
    assert "no study to resume" in capsys.readouterr().err


@pytest.mark.integration
def test_a_tuning_killed_midway_resumes_without_running_a_trial_twice(tmp_path, fmu_dir, capsys):
    args = ["--trials", "7", "--batch", "2", "--workers", "1", "--no-plots", "--no-progress", "--fmu-dir", str(fmu_dir)]
    assert main(["tune", str(SHORT), "--out", str(tmp_path / "whole"), *args]) == 0
    whole = pd.read_csv(tmp_path / "whole" / "trials.csv")
    killed = tmp_path / "killed"
    assert main(["tune", str(SHORT), "--out", str(killed), *args]) == 0
    lines = (killed / "trials.jsonl").read_text().splitlines()
    (killed / "trials.jsonl").write_text("\n".join(lines[:4]) + "\n" + lines[4][:10])  # killed writing trial 4
    capsys.readouterr()
    assert main(["tune", str(SHORT), "--resume", str(killed), *args]) == 0
    err = capsys.readouterr().err
    assert "line 5 was cut short" in err
    # trials 0-3 told from the journal, said once (not once per batch: a resumed compare had hundreds of lines)
    assert re.findall(r"resuming: .*", err) == [f"resuming: 4 of 7 trials recorded in {killed / 'trials.jsonl'}, "
                                                "3 to run"]
    resumed = pd.read_csv(killed / "trials.csv")
    columns = [c for c in whole if c != "wall_time_s"]
    pd.testing.assert_frame_equal(resumed[columns], whole[columns])
    journalled = [json.loads(line)["run"] for line in (killed / "trials.jsonl").read_text().splitlines()]
    assert sorted(journalled) == list(range(7)) and len(journalled) == len(set(journalled))  # none twice
    assert main(["tune", str(SHORT), "--resume", str(killed), *args[:-2], "--seed", "3", "--fmu-dir",
                 str(fmu_dir)]) == 2  # another seed is another study: refused, not mixed
    assert "other settings" in capsys.readouterr().err


@pytest.mark.integration
def test_the_matched_comparison_resumed_continues_its_searches(tmp_path, fmu_dir):
    """Issue 29, M10: `hosmc compare --resume` started every search again from zero."""
    from hosmc.studies.matched import matched_comparison

    kwargs = dict(trials=3, workers=1, seeds=1, contenders=["PID"], levels=(0.0,), montecarlo_samples=0,
                  echo=lambda *a: None)
    whole = matched_comparison(tmp_path / "whole", fmu_dir, **kwargs)
    killed = tmp_path / "killed"
    matched_comparison(killed, fmu_dir, **kwargs)
    journal = killed / "matched" / "T1" / "noise0" / "PID" / "seed0" / "trials.jsonl"
    lines = journal.read_text().splitlines()
    journal.write_text(lines[0] + "\n")  # killed after trial 0 of the search
    with pytest.raises(ScenarioError, match="--overwrite"):  # not resumed: the journal is not emptied
        matched_comparison(killed, fmu_dir, **kwargs)
    resumed = matched_comparison(killed, fmu_dir, resume=True, **kwargs)
    columns = [c for c in whole if not c.endswith("_wall_s")]
    pd.testing.assert_frame_equal(resumed[columns], whole[columns])
    runs = [json.loads(line)["run"] for line in journal.read_text().splitlines()]
    assert sorted(runs) == [0, 1, 2]  # trial 0 from the journal, 1 and 2 run once each
