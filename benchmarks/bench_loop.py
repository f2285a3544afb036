"""The T1 ARBFNN closed loop (1 ms, 10 s) in every engine, side by side, as wall-time ratios.

    python -m benchmarks.bench_loop [--rounds 5] [--horizon 10]

Variants are run in interleaved rounds (ABCD ABCD ...) so that a noisy machine slows all alike; the
table gives the median over the rounds. Rows: the in-process loop (the limit: no FMI), our fmpy master
(Gauss-Seidel, every output recorded; and recording only theta, omega, u), our master in Jacobi, both FMUs
as FMI 3.0 builds (the same Python behind the FMI 3.0 front, arrays moved whole), the
exported SSP in libcosim (Jacobi), and bare pairs of trivial FMUs in our master: a plain pythonfmu slave
(every call through the binary's Python adapter) and a HosmcSlave (through the binary's direct binding: our
floor). The ablation rows undo one speed-up each, on the every-output run: the compiled per-step calls
(benchmarks/ctypes_calls.py, passed as calls_kind), the binary's direct binding (both FMUs built with binding=False, the
HOSMC_NO_BINDING build: every call through the adapter), the frozen heap (the Execution's freeze_gc=False),
and all three.
"""
from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace
from pathlib import Path

from hosmc.builder.package import CONTROLLER, PLANT_NAME, build_package
from hosmc.config.scenario import load_scenario
from hosmc.master.algorithms import GaussSeidel
from hosmc.master.execution import Connection, Execution
from hosmc.master.inprocess import run_inprocess
from hosmc.master.observers import Recorder
from hosmc.master.slave import Slave
from hosmc.runner import extracted, prepare_run, run_prepared, run_scenario

from .common import build_fmus, table
from .ctypes_calls import CtypesBinding


def thawed(scenario, fmu_dir: Path, calls_kind=None) -> None:
    """The scenario run with the heap left unfrozen (the Execution's freeze_gc=False)."""
    prepared = prepare_run(scenario, fmu_dir, calls_kind=calls_kind)
    prepared.execution.freeze_gc = False
    run_prepared(prepared)


def trivial_pair(fmu: Path, horizon_s: float, h: float) -> None:
    slaves = [Slave(name, fmu, extracted(fmu)) for name in ("a", "b")]
    ex = Execution(slaves, [Connection("a.out", "b.u_in"), Connection("b.out", "a.u_in")], GaussSeidel(), h)
    ex.add_recorder(Recorder())
    ex.run(horizon_s)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--horizon", type=float, default=10.0)
    args = parser.parse_args()
    fmu_dir = build_fmus()
    trivial = build_package("benchmarks.trivial", "trivial_slave", "Trivial", fmu_dir / "Trivial.fmu")
    trivial_slots = build_package("benchmarks.trivial", "trivial_slots_slave", "TrivialSlots",
                                  fmu_dir / "TrivialSlots.fmu")
    unbound = {CONTROLLER: build_package("hosmc.fmu_src", "arbfnn_hosmc_slave", CONTROLLER,
                                              fmu_dir / "unbound" / "ArbfnnHosmc.fmu", {"n": 2}, binding=False),
               PLANT_NAME: build_package("hosmc.plant_fmu", "cart_pole_slave", PLANT_NAME,
                                         fmu_dir / "unbound" / "CartPole.fmu", binding=False)}
    base = load_scenario("T1_arbfnn")
    scenario = replace(base, run=replace(base.run, horizon_s=args.horizon))
    no_binding = replace(scenario, fmus=tuple(replace(f, fmu=str(unbound[f.fmu])) for f in scenario.fmus))
    lean = replace(scenario, run=replace(scenario.run, record=("plant.theta", "plant.omega", "controller.u")))
    jacobi = replace(scenario, run=replace(scenario.run, algorithm="jacobi"))
    fmi3 = replace(scenario, fmus=tuple(replace(f, fmi=3) for f in scenario.fmus))
    h = scenario.run.step_size_s
    variants = {
        "in-process loop (no FMI)": lambda: run_inprocess(scenario),
        "fmpy master, Gauss-Seidel, all outputs": lambda: run_scenario(scenario, fmu_dir),
        "fmpy master, Gauss-Seidel, theta/omega/u": lambda: run_scenario(lean, fmu_dir),
        "fmpy master, Jacobi, all outputs": lambda: run_scenario(jacobi, fmu_dir),
        "fmpy master, Gauss-Seidel, FMI 3.0 FMUs": lambda: run_scenario(fmi3, fmu_dir),
        "trivial pythonfmu pair, fmpy master": lambda: trivial_pair(trivial, args.horizon, h),
        "trivial pair, HosmcSlave (direct binding)": lambda: trivial_pair(trivial_slots, args.horizon, h),
    }
    variants.update({
        "  ablation: ctypes calls": lambda: run_scenario(scenario, fmu_dir, calls_kind=CtypesBinding),
        "  ablation: no direct binding": lambda: run_scenario(no_binding, fmu_dir),
        "  ablation: heap not frozen": lambda: thawed(scenario, fmu_dir),
        "  ablation: all three undone": lambda: thawed(no_binding, fmu_dir, CtypesBinding),
    })
    try:
        from hosmc.interop.libcosim import run_libcosim

        variants["libcosim (exported SSP), Jacobi"] = lambda: run_libcosim(jacobi, fmu_dir)
    except ImportError:  # pragma: no cover
        pass
    for run in variants.values():  # warm up: imports, extraction, first loads
        run()
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(args.rounds):
        for name, run in variants.items():
            start = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - start)
    steps = round(args.horizon / h)
    limit = statistics.median(times["in-process loop (no FMI)"])
    rows = []
    for name, samples in times.items():
        wall = statistics.median(samples)
        rows.append([name, wall, steps / wall, args.horizon / wall, wall / limit, min(samples), max(samples)])
    print(f"T1 ARBFNN closed loop, h = {h} s, {args.horizon} s simulated ({steps} steps), median of {args.rounds} "
          "interleaved rounds")
    print(table(["engine", "wall s", "steps/s", "x real time", "x in-process", "min s", "max s"], rows))


if __name__ == "__main__":
    main()
