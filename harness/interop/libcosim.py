"""Run a scenario in libcosim (the Open Simulation Platform's engine, via libcosimpy): a second,
independent master for the same SSP. It runs the self-contained package as any SSP tool would, from the
folder alone: the step size from the package's OSP annotation, the reference and disturbances as the
package's signal components. Its fixed-step algorithm transfers values after every step, as our Jacobi."""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

import pandas as pd

from hosmc.config.scenario import Scenario
from hosmc.errors import ScenarioError
from hosmc.interop.ssp import signal_components, write_ssp
from hosmc.runner import REFERENCE_COLUMN, fmu_paths, with_items_of

NANOSECONDS = 1_000_000_000


def run_libcosim(scenario: Scenario, fmu_dir: Path, record: tuple[str, ...] = ()) -> pd.DataFrame:
    """time, the `record` columns (default: the metrics' output and control) and reference.y_d."""
    try:
        from libcosimpy.CosimEnums import CosimVariableType
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
    except ImportError as err:  # an optional engine: say how to get it
        raise ScenarioError(scenario.path, "--engine", f"libcosim is an optional engine: pip install 'hosmc[cosim]' "
                                                       f"({err})") from None
    if scenario.run.algorithm != "jacobi":
        raise ScenarioError(scenario.path, "run.algorithm", "libcosim's fixed-step algorithm is Jacobi: set "
                                                            "run.algorithm = \"jacobi\" to compare like with like")
    if scenario.noise or scenario.parameter_changes or scenario.run.decimation:
        raise ScenarioError(scenario.path, "events", "the libcosim engine supports references and disturbances "
                                                     "only (no noise, parameter changes or decimation)")
    if any(d.target in {t for _, t in scenario.connections} for d in scenario.disturbances):
        raise ScenarioError(scenario.path, "events.disturbances", "a disturbance component drives its input: one "
                                                                  "on a connected input is not supported")
    log_output_level(CosimLogLevel.WARNING)
    record = record or (scenario.metrics.output, scenario.metrics.control)
    h = scenario.run.step_size_s
    h_ns = round(h * NANOSECONDS)
    if abs(h_ns / NANOSECONDS - h) > 1e-15:
        raise ScenarioError(scenario.path, "run.step_size_s", "libcosim counts whole nanoseconds")
    with tempfile.TemporaryDirectory(prefix="hosmc_ssp_") as tmp:
        # the self-contained package (the reference and disturbances inside, the step size in its annotation),
        # run as any SSP tool would: from the folder alone
        scenario = with_items_of(scenario, fmu_dir)  # law = "PID" as the Integer the build below takes
        paths = fmu_paths(scenario, fmu_dir, enumerations=False)  # libcosim drops FMI 2.0 Enumerations
        signals = signal_components(scenario, paths)
        ssp = write_ssp(scenario, paths, Path(tmp) / "system", fmu_dir, signals)
        execution = CosimExecution.from_ssp_file(str(ssp))
        names = [f.name for f in scenario.fmus] + [name for name, _, _ in signals]
        index = {name: execution.slave_index_from_instance_name(name) for name in names}
        refs = {name: {v.name.decode(): v.reference for v in execution.slave_variables(i)} for name, i in index.items()}

        def locate(qualified: str) -> tuple[int, int]:
            inst, _, var = qualified.partition(".")
            return index[inst], refs[inst][var]

        observer = CosimObserver.create_last_value()
        initial = CosimObserver.create_time_series()  # it keeps the sample of step 0: the values after init
        execution.add_observer(observer)
        execution.add_observer(initial)
        reference = f"{signals[0][0]}.y[1]" if scenario.reference is not None else None  # the reference comes first
        watched = [locate(c) for c in (*record, *([reference] if reference else []))]
        for i, vr in watched:
            initial.start_time_series(i, vr, CosimVariableType.REAL)
        steps = round(scenario.run.horizon_s / h)
        t0 = scenario.run.start_time_s
        rows = [[t0, *[0.0] * (len(record) + 1)]]
        for k in range(steps):
            execution.step()
            values = [observer.last_real_values(i, [vr])[0] for i, vr in watched]
            rows.append([t0 + (k + 1) * h, *values, *([] if reference else [0.0])])
            if k == 0:  # row 0: the values at t_0, after initialization, as libcosim's observer sampled them
                for column, (i, vr) in enumerate(watched, start=1):
                    _, step_numbers, samples = initial.time_series_real_samples(i, vr, 0, 2)  # 1 gives none
                    rows[0][column] = samples[list(step_numbers).index(0)] if 0 in list(step_numbers) else math.nan
        del execution  # libcosim removes its unpacked FMUs when the execution is destroyed
    return pd.DataFrame(rows, columns=["time", *record, REFERENCE_COLUMN])
