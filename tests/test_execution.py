"""The master: stepping order with fake slaves (unit level), then real FMUs: the co-simulated loop equals
the in-process loop, failures midway keep their partial results, manipulators and decimation."""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from hosmc.builder.package import build_package
from hosmc.config.scenario import load_scenario, parse_scenario
from hosmc.errors import ScenarioError
from hosmc.fmu_common.signals import Constant, Step
from hosmc.master.algorithms import GaussSeidel, Jacobi
from hosmc.master.execution import Connection, Execution
from hosmc.master.inprocess import run_inprocess
from hosmc.master.manipulators import InputSignal, ParameterChange, ReferenceGenerator, SensorNoise
from hosmc.master.observers import Recorder
from hosmc.runner import run_scenario

H = 0.1


class FakeSlave:
    """Stands in for an FMU to test the stepping logic only: `clock` outputs y = t after each step;
    `echo` outputs out = the input it held during its last step."""

    def __init__(self, name: str, kind: str):
        self.name, self.kind = name, kind
        self.outputs = ["y"] if kind == "clock" else ["out"]
        self.variables = {"y": SimpleNamespace(causality="output", start=None),
                          "u_in": SimpleNamespace(causality="input", start=0.0),
                          "out": SimpleNamespace(causality="output", start=None)}
        self.value, self.held, self.steps = 0.0, 0.0, []

    def is_input(self, name):
        return self.variables[name].causality == "input"

    def vr(self, name):
        return name

    def variable(self, name):
        return self.variables[name]

    def instantiate(self, t0, stop, params):
        self.value = 0.0

    def set_real(self, vrs, values):
        for _vr, v in zip(vrs, values):
            self.held = v

    def input_sender(self, vrs):
        return lambda values: self.set_real(vrs, values)

    def step(self, t, h):
        self.steps.append((round(t, 12), round(h, 12)))
        self.value = t + h if self.kind == "clock" else self.held

    def read(self):
        return [self.value]

    def per_step_calls(self):
        return self.step, self.read

    def set_value(self, name, value):
        self.params = {name: value}

    def close(self):
        pass


def run_fakes(algorithm, steps=5, decimation=None):
    clock, echo = FakeSlave("clock", "clock"), FakeSlave("echo", "echo")
    ex = Execution([clock, echo], [Connection("clock.y", "echo.u_in")], algorithm, H, decimation=decimation)
    recorder = Recorder()
    ex.add_recorder(recorder)
    result = ex.run(steps * H)
    return result.frame, clock, echo


def test_jacobi_delays_every_connection_by_one_step():
    frame, _, _ = run_fakes(Jacobi())
    assert np.allclose(frame["echo.out"].iloc[1:], frame["clock.y"].iloc[1:] - H)


def test_gauss_seidel_feeds_what_was_just_computed():
    frame, _, _ = run_fakes(GaussSeidel(["clock", "echo"]))
    assert np.allclose(frame["echo.out"], frame["clock.y"])
    frame, _, _ = run_fakes(GaussSeidel(["echo", "clock"]))  # the reverse order delays like Jacobi
    assert np.allclose(frame["echo.out"].iloc[1:], frame["clock.y"].iloc[1:] - H)


def test_integer_time_and_decimation():
    frame, clock, echo = run_fakes(GaussSeidel(["clock", "echo"]), steps=6, decimation={"echo": 3})
    assert clock.steps == [(round(k * H, 12), H) for k in range(6)]
    assert echo.steps == [(0.0, round(3 * H, 12)), (round(3 * H, 12), round(3 * H, 12))]
    assert list(frame["time"]) == [k * H for k in range(7)]  # t_k = t_0 + k h, never accumulated


def test_manipulators_add_on_connections_and_set_parameters():
    clock, echo = FakeSlave("clock", "clock"), FakeSlave("echo", "echo")
    ex = Execution([clock, echo], [Connection("clock.y", "echo.u_in")], GaussSeidel(["clock", "echo"]), H)
    ex.add_manipulator(InputSignal("echo.u_in", Step(0.25, 10.0)))
    ex.add_manipulator(ParameterChange("echo.gain", 0.3, 2.0))
    recorder = Recorder()
    ex.add_recorder(recorder)
    frame = ex.run(0.5).frame
    assert np.allclose(frame["echo.out"], frame["clock.y"] + np.where(frame["time"] >= 0.35, 10.0, 0.0))
    assert echo.params == {"gain": 2.0}


def test_sensor_noise_is_seeded():
    def noisy(seed):
        clock, echo = FakeSlave("clock", "clock"), FakeSlave("echo", "echo")
        ex = Execution([clock, echo], [Connection("clock.y", "echo.u_in")], GaussSeidel(), H)
        ex.add_manipulator(SensorNoise("echo.u_in", 0.1, seed))
        ex.add_recorder(Recorder())
        return ex.run(2.0).frame["echo.out"].to_numpy()
    assert np.array_equal(noisy(3), noisy(3)) and not np.array_equal(noisy(3), noisy(4))


def test_a_second_run_of_the_same_execution_repeats_the_first():
    """Manipulators start each run afresh: the noise sequence, the one-off change, a constant reference."""
    clock, echo = FakeSlave("clock", "clock"), FakeSlave("echo", "echo")
    ex = Execution([clock, echo], [Connection("clock.y", "echo.u_in")], GaussSeidel(), H)
    ex.add_manipulator(SensorNoise("echo.u_in", 0.1, 7))
    ex.add_manipulator(ParameterChange("echo.gain", 0.3, 2.0))
    ex.add_recorder(Recorder())
    first = ex.run(1.0).frame
    echo.params = {}
    second = ex.run(1.0).frame
    assert first.equals(second) and echo.params == {"gain": 2.0}


def test_a_time_invariant_reference_is_set_once_and_held():
    clock, echo = FakeSlave("clock", "clock"), FakeSlave("echo", "echo")
    echo.variables["ref[1]"] = SimpleNamespace(causality="input", start=0.0)
    ex = Execution([clock, echo], [], GaussSeidel(), H)
    reference = ReferenceGenerator("echo", Constant(0.7), 1, prefix="ref")
    calls = []
    reference.signal = SimpleNamespace(time_invariant=True,
                                       derivative=lambda t, order: (calls.append(t), 0.7)[1])
    ex.add_manipulator(reference)
    ex.add_recorder(Recorder())
    frame = ex.run(0.5).frame
    assert np.allclose(frame["echo.ref[1]"].iloc[1:], 0.7) and np.allclose(frame["echo.out"].iloc[1:], 0.7)
    assert calls == [0.0]
    ex.run(0.5)
    assert calls == [0.0, 0.0]  # set again at the start of the next run


def test_unknown_names_are_refused():
    clock, echo = FakeSlave("clock", "clock"), FakeSlave("echo", "echo")
    with pytest.raises(KeyError, match="no instance named 'nope'"):
        Execution([clock, echo], [Connection("nope.y", "echo.u_in")], Jacobi(), H).run(H)


# --- with the real FMUs ----------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["T1_arbfnn", "T2_drsmc", "T3_arbfnn", "T4_pid"])
def test_cosimulated_loop_equals_the_in_process_loop(fmu_dir, name):
    scenario = load_scenario(name)
    result = run_scenario(scenario, fmu_dir)
    assert result.completed and len(result.frame) == 10001
    ref = run_inprocess(scenario)
    for column in ("plant.theta", "plant.omega", "controller.u", "reference.y_d"):
        assert np.max(np.abs(result.frame[column].to_numpy() - ref[column].to_numpy())) <= 1e-9, column


def test_results_are_reproducible(fmu_dir):
    scenario = load_scenario("T2_arbfnn")
    a, b = run_scenario(scenario, fmu_dir).frame, run_scenario(scenario, fmu_dir).frame
    assert a.equals(b)


def test_jacobi_on_the_real_loop_delays_u_by_one_step(fmu_dir):
    scenario = load_scenario("T1_pid")
    jacobi = replace(scenario, run=replace(scenario.run, algorithm="jacobi", horizon_s=0.05))
    frame = run_scenario(jacobi, fmu_dir).frame
    assert np.array_equal(frame["plant.F"].to_numpy()[2:], frame["controller.u"].to_numpy()[1:-1])


@pytest.fixture(scope="module", params=["adapter", "direct"])
def failing_fmu(request, tmp_path_factory) -> Path:
    """The same failing slave twice: every call through the binary's Python adapter (the ablation build), and
    through its direct binding (buffers and step), so that both report failures alike."""
    return build_package("tests.fixtures.failing", "failing_slave", "Failing",
                         tmp_path_factory.mktemp("failing") / "Failing.fmu", binding=request.param == "direct")


def failing_scenario(fmu: Path, mode: int, horizon: float = 1.0):
    data = {"system": {"fmus": {"plant": {"fmu": "CartPole"},
                                "failing": {"fmu": str(fmu), "parameters": {"mode": mode, "fail_at_s": 0.5}}},
                       "connections": [{"from": "plant.theta", "to": "failing.u_in"},
                                       {"from": "failing.out", "to": "plant.F"}]},
            "run": {"horizon_s": horizon, "step_size_s": 0.001, "order": ["failing", "plant"]},
            "metrics": {"output": "plant.theta", "control": "failing.out"}}
    return parse_scenario(data, "failing.toml", fmu.parent)


@pytest.mark.parametrize("mode,status", [(1, "error"), (2, "discard"), (3, "error")])
def test_a_failure_midway_keeps_the_results_and_says_where(fmu_dir, failing_fmu, mode, status):
    result = run_scenario(failing_scenario(failing_fmu, mode), fmu_dir)
    assert not result.completed
    err = result.failure
    assert (err.instance, err.function, err.status) == ("failing", "fmi2DoStep", status)
    assert err.time_s == pytest.approx(0.5) and result.stopped_at_s == pytest.approx(0.5)
    assert len(result.frame) == 501 and result.frame["time"].iloc[-1] == pytest.approx(0.5)
    assert np.isfinite(result.frame["plant.theta"]).all()
    if mode == 1:
        assert "failing on purpose" in err.detail
    if mode == 3:
        assert "raised on purpose" in err.detail


@pytest.mark.parametrize("target,message", [("plant.theta_0_rad", "theta_0_rad of plant (CartPole.fmu) is a fixed "
                                                                 "parameter"),
                                            ("plant.nosuch", "CartPole.fmu has no parameter 'nosuch'")])
def test_a_parameter_change_on_a_parameter_that_cannot_change_is_refused_before_the_run(fmu_dir, target, message):
    data = {"system": {"fmus": {"plant": {"fmu": "CartPole"}}, "connections": []},
            "run": {"horizon_s": 0.1, "step_size_s": 0.001},
            "events": {"parameter_changes": [{"target": target, "time_s": 0.05, "value": 0.2}]},
            "metrics": {"output": "plant.theta", "control": "plant.F"}}
    with pytest.raises(ScenarioError) as err:
        run_scenario(parse_scenario(data, "changes.toml", fmu_dir), fmu_dir)
    assert err.value.key == "events.parameter_changes[0].target" and message in str(err.value)


class _Rows:
    """An execution as the Recorder sees it: one output and one input, their values a function of the step."""

    def __init__(self):
        self.k = 0

    def output_columns(self):
        return ["a.y"]

    def input_columns(self):
        return ["a.u"]

    def snapshot(self):
        self.k += 1
        return ((math.sin(self.k),),), ((math.cos(self.k) * 1e3,),)


class _Sink:
    def __init__(self):
        self.blocks = []

    def write(self, columns, block):
        self.blocks.append(block.copy())


def test_rows_flushed_by_the_clock_reach_the_taps_in_the_same_blocks():
    """A slow run writes its rows at least every flush_every_s (a kill loses at most that); the taps (the
    streamed metrics) still see blocks of exactly chunk_rows, so their numbers do not depend on the clock."""
    from hosmc.master.observers import Recorder

    seen = {}
    for every in (math.inf, 0.0):
        sink, taps = _Sink(), []
        recorder = Recorder(sink=sink, chunk_rows=1000, taps=[lambda c, b, taps=taps: taps.append(b.copy())],
                            flush_every_s=every)
        execution = _Rows()
        recorder.simulation_initialized(execution, 0.0)
        for k in range(1, 2600):
            recorder.step_complete(execution, k * 1e-3)
        recorder.flush(final=True)
        seen[every] = (sink.blocks, taps)
    (slow_sink, slow_taps), (fast_sink, fast_taps) = seen[math.inf], seen[0.0]
    assert [len(b) for b in slow_taps] == [len(b) for b in fast_taps] == [1000, 1000, 600]
    assert all((a == b).all() for a, b in zip(slow_taps, fast_taps))
    assert len(fast_sink) > len(slow_sink) == 3 and (np.vstack(fast_sink) == np.vstack(slow_sink)).all()
