"""Adding a law is one module in fmu_src/laws/ and one registry row: shown on a copy of the package with a toy
law, built, run and tuned through the command line (no other file of the harness or the FMU changes)."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

import hosmc

pytestmark = pytest.mark.integration
PACKAGE = Path(hosmc.__file__).resolve().parent  # harness/, installed as hosmc
ROOT = PACKAGE.parent
TOY = '''"""A toy law for the test: u = -toy_gain (e + e') / g_n."""
from __future__ import annotations

from ...fmu_common.parameters import ParamSpec
from .base import Command, Controller


class ToyController(Controller):
    law = 7

    @classmethod
    def own_parameters(cls, n):
        return [ParamSpec("toy_gain", 40.0, "Gain of the toy law", min=0.0, min_exclusive=True)]

    @classmethod
    def search_space(cls, r, values):
        return {"toy_gain": (5.0, 400.0)}

    def _control(self, x, yd, e, s) -> Command:
        g = self.bounded_gain(x)
        de = e[1] if self.n > 1 else 0.0
        return Command(-self.values["toy_gain"] * (e[0] + de) / g, s[self.r - 1], 0.0, g)
'''
ROW = '    Law(7, "TOY", "toy", "ToyController", "a toy law added by a test"),\n'


def _copy_of_the_package(dest: Path) -> Path:
    """The installed layout of hosmc (harness/ with the FMU packages inside) in dest/hosmc."""
    package = dest / "hosmc"
    ignore = shutil.ignore_patterns("__pycache__")
    shutil.copytree(PACKAGE, package, ignore=ignore)
    for folder in ("fmu_common", "fmu_src", "plant_fmu", "duffing_fmu", "signal_fmu"):
        shutil.copytree(ROOT / folder, package / folder, ignore=ignore)
    return package


def test_a_toy_law_is_one_module_and_one_registry_row(tmp_path):
    package = _copy_of_the_package(tmp_path / "site")
    laws = package / "fmu_src" / "laws"
    (laws / "toy.py").write_text(TOY)
    registry = (laws / "registry.py").read_text()
    last = registry.index("\n)\nBY_NUMBER")
    (laws / "registry.py").write_text(registry[:last + 1] + ROW + registry[last + 1:])
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    fmus, scenario = tmp_path / "fmus", tmp_path / "toy.toml"
    text = (PACKAGE / "config" / "scenarios" / "T1_arbfnn.toml").read_text()
    scenario.write_text(text.replace("\nlaw = 1\n", '\nlaw = "TOY"\n').replace("horizon_s = 10.0", "horizon_s = 2.0"))

    def hosmc_cli(*args):
        done = subprocess.run([sys.executable, "-m", "hosmc", *map(str, args), "--fmu-dir", str(fmus)], env=env,
                              capture_output=True, text=True, timeout=900, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        return done

    shown = subprocess.run([sys.executable, "-c", "import hosmc; print(hosmc.__file__)"], env=env,
                           capture_output=True, text=True, cwd=tmp_path).stdout
    assert shown.strip() == str(package / "__init__.py")  # the copy, not the checkout
    hosmc_cli("run", scenario, "--out", tmp_path / "run", "--no-progress")
    summary = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert summary["completed"] and summary["metrics"]["IAE"] < 0.5  # the toy law holds the pole up
    from fmpy import read_model_description

    model = read_model_description(str(fmus / "ArbfnnHosmc.fmu"))
    law = next(v for v in model.modelVariables if v.name == "law")
    assert ("TOY", "7") in [(item.name, item.value) for item in law.declaredType.items]
    assert any(v.name == "toy_gain" and v.causality == "parameter" for v in model.modelVariables)
    hosmc_cli("tune", scenario, "--out", tmp_path / "tune", "--trials", "4", "--batch", "2", "--workers", "1",
              "--no-plots", "--no-progress")
    trials = pd.read_csv(tmp_path / "tune" / "trials.csv")
    assert len(trials) == 4 and "toy_gain" in trials and trials["toy_gain"].nunique() > 1
    assert trials["toy_gain"].between(5.0, 400.0).all()
