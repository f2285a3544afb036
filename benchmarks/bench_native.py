"""The native FMUs against the Python ones, measured in one run: the controller's doStep in a C host (median,
p99, max) and its first fmi2Instantiate, T1 over 10 s in our master, and `hosmc compare --no-search`.

    python -m benchmarks.bench_native [--steps 20000] [--no-compare]

Every FMU is built fresh. T1 and compare run with every FMU Python, and with every FMU native (`--native`).
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

from fmpy import read_model_description

from hosmc.builder.native import build_native_controller, fmi_headers
from hosmc.config.scenario import load_scenario
from hosmc.runner import run_scenario, use_native

from .common import build_fmus, table

HERE = Path(__file__).resolve().parent


def c_host_timing(fmu: Path, steps: int, work: Path, rounds: int = 3) -> dict:
    """(first instantiation s, doStep percentiles us) of `fmu` in the C timing host: of the round (a fresh
    process each) with the lowest median, this VM's clock and neighbours being noisy; `medians`: every round's."""
    found = [_c_host_round(fmu, steps, work / f"round{i}") for i in range(rounds)]
    best = min(found, key=lambda r: r["median"])
    return {**best, "medians": [round(r["median"], 3) for r in found]}


def _c_host_round(fmu: Path, steps: int, work: Path) -> dict:
    work.mkdir(parents=True, exist_ok=True)
    exe = work / "timing_host"
    if not exe.exists():
        subprocess.run(["gcc", "-O2", "-o", str(exe), str(HERE / "native" / "timing_host.c"), f"-I{fmi_headers()}",
                        f"-I{HERE.parent / 'tests' / 'native'}", "-ldl", "-lm"], check=True)
    folder = work / fmu.stem / fmu.parent.name
    zipfile.ZipFile(fmu).extractall(folder)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    binary = folder / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    done = subprocess.run([str(exe), str(binary), md.guid, (folder / "resources").as_uri(), str(steps),
                           str(vr["x[1]"]), str(vr["x[2]"]), str(vr["u"])], capture_output=True, text=True, check=True)
    lines = done.stdout.splitlines()
    took = sorted(float(v) * 1e6 for v in lines[1:])
    return {"instantiate_s": float(lines[0].split()[1]), "median": statistics.median(took),
            "p99": took[int(0.99 * len(took))], "max": took[-1]}


def t1_seconds(fmu_dir: Path, native: bool) -> float:
    use_native(native)
    scenario = load_scenario("T1_arbfnn")
    run_scenario(scenario, fmu_dir)  # warm: the instances' first start is not the run's cost
    start = time.perf_counter()
    result = run_scenario(scenario, fmu_dir)
    assert result.completed
    use_native(False)
    return time.perf_counter() - start


def compare_seconds(fmu_dir: Path, native: bool, out: Path) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "hosmc", "compare", "--no-search", "--out", str(out), "--fmu-dir",
                    str(fmu_dir), "--workers", "2", "--no-progress", *(["--native"] if native else [])],
                   check=True, capture_output=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--no-compare", action="store_true", help="skip the `hosmc compare` timing (minutes)")
    args = parser.parse_args()
    fmu_dir = build_fmus()
    native = build_native_controller(fmu_dir / "native" / "ArbfnnHosmc.fmu", 2)
    with tempfile.TemporaryDirectory(prefix="hosmc_bench_native_") as tmp:
        work = Path(tmp)
        python_c, native_c = (c_host_timing(f, args.steps, work) for f in (fmu_dir / "ArbfnnHosmc.fmu", native))
        keys = ("median", "p99", "max")
        rows = [["Python FMU", python_c["instantiate_s"] * 1e3, *(python_c[k] for k in keys)],
                ["native FMU", native_c["instantiate_s"] * 1e3, *(native_c[k] for k in keys)],
                ["ratio", python_c["instantiate_s"] / native_c["instantiate_s"],
                 *(python_c[k] / native_c[k] for k in keys)]]
        print(f"The controller in a C host ({args.steps} steps of 1 ms; doStep in microseconds; the best of 3 "
              f"rounds by median, the rounds' medians: Python {python_c['medians']}, native {native_c['medians']})")
        print(table(["FMU", "1st instantiate ms", "doStep median", "p99", "max"], rows))
        t1 = {native: t1_seconds(fmu_dir, native) for native in (False, True)}
        print(f"\nT1 over 10 s (10,000 steps) in our master: Python FMUs {t1[False]:.3g} s, native FMUs "
              f"{t1[True]:.3g} s, ratio {t1[False] / t1[True]:.3g}")
        if not args.no_compare:
            c = {native: compare_seconds(fmu_dir, native, work / f"compare{native}") for native in (False, True)}
            print(f"hosmc compare --no-search --workers 2: without --native {c[False]:.3g} s, with {c[True]:.3g} s, "
                  f"ratio {c[False] / c[True]:.3g}")


if __name__ == "__main__":
    main()
