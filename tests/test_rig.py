"""The rig (hosmc rig / rig-plant over UDP): frames, the sequence counter, the fail-safe and the rig file's checks
in process; then both sides as real processes over loopback, with the real FMUs (native by default): lockstep
equal to `hosmc run`, free-running at 1 kHz, faults injected by the relay, signals, refusals."""
from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hosmc.config.toml_writer import dumps
from hosmc.errors import ScenarioError
from hosmc.rig.config import BUILTIN_RIGS, load_rig
from hosmc.rig.failsafe import HOLD, RUN, SAFE, FailSafe
from hosmc.rig.frames import Field, Layout, SequenceTracker

BUILTIN = tomllib.loads((BUILTIN_RIGS / "cartpole_udp.toml").read_text())


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rig_file(folder: Path, name: str = "rig", controller_port: int | None = None, bench_port: int | None = None,
             **changes) -> Path:
    """The built-in rig with its own ports (and any top-level or section changes: `failsafe={...}`)."""
    data = json.loads(json.dumps(BUILTIN))
    data["transport"]["controller"] = f"127.0.0.1:{controller_port or free_port()}"
    data["transport"]["bench"] = f"127.0.0.1:{bench_port or free_port()}"
    for key, value in changes.items():
        if isinstance(value, dict):
            data.setdefault(key, {}).update(value)
        else:
            data[key] = value
    path = folder / f"{name}.toml"
    path.write_text(dumps(data))
    return path


# --- frames -------------------------------------------------------------------------------------------------
def test_a_frame_round_trips_and_integer_fields_scale_and_clip():
    layout = Layout([Field("sequence", "uint16", 0), Field("value", "float32", 2, "a.x", "b.y"),
                     Field("value", "int16", 6, "a.u", "b.F", scale=0.01, bias=1.0, low=-100.0, high=100.0),
                     Field("value", "float64", 8, "a.v", "b.w")], "big")
    assert layout.size == 16
    data, clipped = layout.pack([0.5, 2.345, -7.25], sequence=70000)
    assert clipped == 0 and len(data) == 16
    seq, _, _, values, finite = layout.unpack(data)
    assert seq == 70000 % 65536 and finite
    assert values[0] == 0.5 and values[1] == pytest.approx(2.35, abs=0.005) and values[2] == -7.25
    _, clipped = layout.pack([1.0, 500.0, 0.0])  # beyond max = 100, and beyond what int16 holds at this scale
    assert clipped == 1
    assert layout.unpack(layout.pack([1.0, 500.0, 0.0])[0])[3][1] == pytest.approx(100.0)
    _, clipped = layout.pack([1.0, 99.0, 0.0])  # in range, but (99 - 1) / 0.01 = 9800 fits int16: not clipped
    assert clipped == 0
    with pytest.raises(ValueError, match="a.v.*not finite"):
        layout.pack([1.0, 0.0, math.nan])
    assert layout.unpack(data[:-1]) is None
    nan = bytearray(data)
    nan[8:16] = np.float64(np.nan).byteswap().tobytes()
    assert layout.unpack(bytes(nan))[4] is False


def test_the_sequence_counter_wraps_and_tells_repeats_late_and_lost_frames():
    tracker = SequenceTracker(16)
    kinds = [tracker.classify(s)[0] for s in (65533, 65534, 65535, 0, 0, 2, 1, 65535, 5)]
    assert kinds == ["new", "new", "new", "new", "duplicate", "new", "out_of_order", "duplicate", "new"]
    assert tracker.newest == 65536 + 5
    assert tracker.lost == 2  # 3 and 4 never came; 1 came late, so it is not lost


def test_the_fail_safe_holds_engages_ramps_and_releases():
    fs = FailSafe(stale_after=3, resume_after=2, safe_value=0.0, ramp_steps=4)
    assert fs.tick(True, 0.0) == RUN
    assert [fs.tick(False, t) for t in (0.1, 0.2)] == [HOLD, HOLD]
    assert fs.tick(False, 0.3) == SAFE and fs.events[-1]["event"] == "engaged"
    assert fs.events[-1]["reason"] == "no fresh measurement for 3 periods"
    ramp = [fs.output([8.0])[0] for _ in range(5)]
    assert ramp == [6.0, 4.0, 2.0, 0.0, 0.0]
    assert [fs.tick(f, 0.4) for f in (True, False, True)] == [SAFE, SAFE, SAFE]  # two fresh in a row are needed
    assert fs.tick(True, 0.5) == RUN and fs.events[-1]["event"] == "released" and not fs.needs_reset
    fs.engage(0.6, "the FMU refused the step", fault=True)
    assert fs.tick(True, 0.7) == SAFE and fs.tick(True, 0.8) == RUN and fs.needs_reset


# --- the rig file -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("change, key, words", [
    ({"period": 1}, "period", "unknown key"),
    ({"transport": {"controller": "localhost:47310"}}, "transport.controller", "numeric IPv4 or IPv6"),
    ({"transport": {"bench": "127.0.0.1:70000"}}, "transport.bench", "1-65535"),
    ({"failsafe": {"safe_value": 5000.0}}, "failsafe.safe_value", "outside the range"),
    ({"failsafe": {"on_resume": "maybe"}}, "failsafe.on_resume", "\"hold\" or \"reset\""),
    ({"control": {"fields": [{"role": "sequence", "type": "uint32"},
                             {"from": "controller.u", "to": "plant.F", "at_byte": 2}]}},
     "control.fields[1].at_byte", "overlaps fields[0]"),
    ({"control": {"fields": [{"role": "sequence", "type": "uint32"},
                             {"from": "controller.u", "to": "plant.F", "at_byte": 65500}]}},
     "control.fields", "longer than a UDP datagram"),
    ({"measurement": {"fields": [{"from": "plant.theta", "to": "controller.x[1]"}]}}, "measurement.fields",
     "role = \"sequence\""),
    ({"measurement": {"fields": [{"role": "sequence", "type": "int16"}]}}, "measurement.fields[0].type",
     "uint16 or uint32"),
    ({"control": {"fields": [{"role": "sequence", "type": "uint32"},
                             {"from": "controller.u", "to": "plant.F", "type": "int17"}]}},
     "control.fields[1].type", "unknown type"),
    ({"control": {"fields": [{"role": "sequence", "type": "uint32"},
                             {"from": "controller.u", "to": "plant.F", "scale": 0.1}]}},
     "control.fields[1].scale", "for integer fields"),
    ({"bench": "controller"}, "bench", "another instance"),
    ({"controller": "ctl"}, "controller", "not an instance"),
])
def test_a_malformed_rig_file_is_refused_naming_the_key(tmp_path, change, key, words):
    path = rig_file(tmp_path, **change)
    with pytest.raises(ScenarioError) as err:
        load_rig(path)
    assert err.value.key == key and words in err.value.message


def test_the_builtin_rig_reads():
    rig = load_rig("cartpole_udp")
    assert rig.measurement.size == 28 and rig.control.size == 24 and rig.period_s == 0.001
    with pytest.raises(ScenarioError, match="cartpole_udq.*no built-in rig.*did you mean 'cartpole_udp'"):
        load_rig("cartpole_udq")


# --- both sides as processes --------------------------------------------------------------------------------
def hosmc(*args) -> list[str]:
    return [sys.executable, "-m", "hosmc", *map(str, args)]


def start(*args, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(hosmc(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


def finish(proc: subprocess.Popen, timeout: float = 120) -> tuple[int, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"{proc.args} did not end in {timeout} s: {err[-2000:]}") from None
    return proc.returncode, out + err


def pair(rig: Path, out: Path, *options, bench_rig: Path | None = None, bench_options=()) -> tuple[dict, dict]:
    """Run the bench and the controller to their end; both metrics.json, after checking both exited 0."""
    bench = start("rig-plant", bench_rig or rig, "--out", out / "bench", *options, *bench_options)
    controller = start("rig", rig, "--out", out / "controller", *options)
    for proc in (controller, bench):
        status, text = finish(proc)
        assert status == 0, text
    return tuple(json.loads((out / side / "metrics.json").read_text()) for side in ("controller", "bench"))


@pytest.mark.integration
@pytest.mark.parametrize("implementation", ["native", "python"])
def test_lockstep_over_udp_equals_hosmc_run(tmp_path, implementation):
    """The sockets change no number: both sides' result.csv equal `hosmc run`'s columns exactly."""
    duration = 10.0 if implementation == "native" else 1.0
    options = ["--lockstep", "--duration", duration] + (["--python"] if implementation == "python" else [])
    controller, bench = pair(rig_file(tmp_path), tmp_path, *options)
    assert controller["completed"] and bench["completed"] and controller["steps"] == round(duration / 1e-3)
    assert controller["frames"]["fresh"] == controller["steps"] and controller["failsafe"]["events"] == []
    done = subprocess.run(hosmc("run", "T1_arbfnn", "--out", tmp_path / "run", "--stop-time", duration,
                                *(["--native"] if implementation == "native" else [])), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    run = pd.read_csv(tmp_path / "run" / "result.csv")
    for side, instance in (("controller", "controller"), ("bench", "plant")):
        rows = pd.read_csv(tmp_path / side / "result.csv")
        assert list(rows.columns[1:]) == [c for c in run.columns if c.startswith(instance + ".")] + \
            (["reference.y_d"] if side == "controller" else [])
        assert len(rows) == len(run)
        for column in rows.columns:
            np.testing.assert_array_equal(rows[column].to_numpy(), run[column].to_numpy(), err_msg=column)


def up(rows: pd.DataFrame) -> bool:
    """Stabilised as in `hosmc run T1_arbfnn` (0.0087 rad after 8 s): never beyond the initial 0.1 rad, and
    the step of 2.5 s rejected."""
    theta = rows["plant.theta"].abs()
    return theta.max() <= 0.1 + 1e-9 and theta[rows.time > 8.0].max() < 0.02


@pytest.mark.integration
def test_free_running_at_1_khz_stabilises_the_pendulum(tmp_path):
    controller, bench = pair(rig_file(tmp_path), tmp_path, "--duration", 10)
    assert controller["completed"] and controller["steps"] == 10000 and bench["steps"] == 10000
    rows = pd.read_csv(tmp_path / "bench" / "result.csv")
    assert rows["plant.fallen"].max() == 0.0
    assert up(rows)
    for side in (controller, bench):
        timing = side["timing"]
        assert timing["overruns"] >= 0 and timing["wake_late"]["count"] == 10000
        assert 0 < timing["wake_late"]["p50_us"] <= timing["wake_late"]["p99_us"] <= timing["wake_late"]["max_us"]
    assert bench["timing"]["round_trip"]["count"] > 5000  # the bench's fresh frames answering one it sent
    trace = pd.read_csv(tmp_path / "controller" / "trace.csv")
    assert len(trace) == 10000 and {"late_us", "receive_us", "step_us", "send_us", "slack_us"} <= set(trace.columns)


def relayed(tmp_path: Path, plan: dict, duration: float, **changes) -> tuple[dict, dict, dict]:
    """Controller and bench with the fault relay between them: (controller metrics, bench metrics, relay log)."""
    c_port, b_port, to_bench, to_controller = (free_port() for _ in range(4))
    controller_rig = rig_file(tmp_path, "controller_rig", c_port, to_bench, **changes)
    bench_rig = rig_file(tmp_path, "bench_rig", to_controller, b_port, **changes)
    log = tmp_path / "faults.json"
    relay = subprocess.Popen([sys.executable, "-m", "hosmc.rig.proxy", controller_rig, "--controller",
                              f"127.0.0.1:{c_port}", "--bench", f"127.0.0.1:{b_port}", "--listen-controller",
                              f"127.0.0.1:{to_bench}", "--listen-bench", f"127.0.0.1:{to_controller}", "--plan",
                              json.dumps(plan), "--log", log, "--duration", str(duration + 60)],
                             stderr=subprocess.PIPE, text=True)
    assert relay.stderr.readline().strip() == "relaying"
    try:
        controller, bench = pair(controller_rig, tmp_path, "--duration", duration, bench_rig=bench_rig)
    finally:
        relay.send_signal(signal.SIGTERM)
        relay.wait(30)
    return controller, bench, json.loads(log.read_text())


@pytest.mark.integration
def test_faults_are_counted_and_the_fail_safe_engages_and_releases(tmp_path):
    plan = {"seed": 3, "drop": 0.03, "duplicate": 0.01, "reorder": 0.01, "nan": 0.01, "truncate": 0.005,
            "delay": {"at_seq": 1000, "hold_s": 0.05}, "silence": {"at_seq": 2500, "for_s": 0.5}}
    controller, _, log = relayed(tmp_path, plan, 5.0)
    frames = controller["frames"]
    first, newest = frames["first_seq"], frames["newest_seq"]
    hit = {k: [s for s in v if first <= s <= newest] for k, v in log.items() if isinstance(v, list)}
    assert all(len(hit[k]) > 5 for k in ("drop", "duplicate", "reorder", "nan", "delayed", "silenced")), hit
    assert frames["duplicate"] == len(hit["duplicate"])
    assert frames["out_of_order"] == len(hit["reorder"])
    assert frames["non_finite"] == len(hit["nan"])
    assert frames["wrong_size"] == len(hit["truncate"])
    assert frames["lost"] == len(hit["drop"]) + len(hit["truncate"]) + len(hit["silenced"])
    assert frames["superseded"] >= len(hit["delayed"]) - 2  # the held burst arrives at once: its newest is taken
    # never a garbage command: every control frame the relay saw was finite and in range
    assert log["control"]["frames"] >= controller["steps"] and log["control"]["non_finite"] == 0
    assert log["control"]["out_of_range"] == 0
    # the fail-safe: engaged stale_after periods after the last fresh frame, released after resume_after fresh ones
    trace = pd.read_csv(tmp_path / "controller" / "trace.csv")
    events = controller["failsafe"]["events"]
    engaged = [e for e in events if e["event"] == "engaged"]
    assert len(engaged) >= 2 and all(e["reason"] == "no fresh measurement for 20 periods" for e in engaged), \
        (events, frames, {k: len(v) for k, v in hit.items()})
    fresh = trace["fresh"].to_numpy().astype(bool)
    safe = trace["failsafe"].to_numpy().astype(bool)
    sent = trace["sent.controller.u"].to_numpy()
    for event in events:
        k = int(round(event["time_s"] / 1e-3))
        if event["event"] == "engaged":
            assert not fresh[k - 19:k + 1].any() and fresh[k - 20] and safe[k] and not safe[k - 1]
            assert sent[k] == 0.0
        else:
            assert fresh[k - 4:k + 1].all() and not safe[k] and safe[k - 1]
    assert (sent[safe] == 0.0).all() and np.isfinite(sent).all()
    seqs = trace["seq"].to_numpy()
    before_silence = int(np.where((seqs >= 0) & (seqs < hit["silenced"][0]))[0].max())  # the last fresh step
    assert any(int(round(e["time_s"] / 1e-3)) == before_silence + 20 for e in engaged), events


@pytest.mark.integration
def test_with_5_percent_loss_the_pendulum_stays_up(tmp_path):
    controller, _, log = relayed(tmp_path, {"seed": 1, "drop": 0.05}, 10.0)
    assert controller["frames"]["lost"] > 300 and controller["failsafe"]["events"] == []
    rows = pd.read_csv(tmp_path / "bench" / "result.csv")
    assert rows["plant.fallen"].max() == 0.0 and up(rows)


@pytest.mark.integration
def test_a_refused_fmu_input_is_a_fail_safe_and_control_resumes_from_reset(tmp_path):
    scenario = tomllib.loads((Path(__file__).resolve().parent.parent / "harness" / "config" / "scenarios" /
                              "T1_arbfnn.toml").read_text())
    scenario["events"]["parameter_changes"] = [{"target": "controller.k_1", "time_s": 1.0, "value": -5.0}]
    (tmp_path / "bad_change.toml").write_text(dumps(scenario))
    rig = rig_file(tmp_path, scenario="bad_change.toml")
    controller, _ = pair(rig, tmp_path, "--duration", 3)
    events = controller["failsafe"]["events"]
    assert [e["event"] for e in events] == ["engaged", "released"], events
    assert "the FMU refused an input" in events[0]["reason"] and "k_1" in events[0]["reason"]
    assert events[0]["time_s"] == pytest.approx(1.0) and "reset" in events[1]["reason"]
    fresh = pd.read_csv(tmp_path / "controller" / "trace.csv")["fresh"].to_numpy().astype(bool)
    released = next(k for k in range(1005, len(fresh)) if fresh[k - 4:k + 1].all())  # 5 fresh in a row after 1 s
    assert events[1]["time_s"] == pytest.approx(released * 1e-3)


@pytest.mark.integration
def test_sigterm_sends_the_safe_output_and_keeps_the_results(tmp_path):
    rig = rig_file(tmp_path, failsafe={"safe_value": 0.0})
    bench = start("rig-plant", rig, "--out", tmp_path / "bench", "--duration", 60)
    controller = start("rig", rig, "--out", tmp_path / "controller", "--duration", 60)
    deadline = time.monotonic() + 60
    while not (tmp_path / "controller" / ".trace.csv.partial").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.5)
    controller.send_signal(signal.SIGTERM)
    status, text = finish(controller)
    assert status == 128 + signal.SIGTERM, text
    summary = json.loads((tmp_path / "controller" / "metrics.json").read_text())
    assert "stopped by signal 15" in summary["stopped"] and not summary["completed"]
    time.sleep(0.3)
    bench.send_signal(signal.SIGINT)
    status, text = finish(bench)
    assert status == 128 + signal.SIGINT, text
    rows = pd.read_csv(tmp_path / "bench" / "result.csv")
    assert rows["plant.F"].iloc[-1] == 0.0 and (rows["plant.F"].abs() > 0).any()
    assert len(pd.read_csv(tmp_path / "controller" / "result.csv")) == summary["steps"] + 1


@pytest.mark.integration
@pytest.mark.parametrize("change, key, words", [
    ({"measurement": {"fields": [{"role": "sequence", "type": "uint32"},
                                 {"from": "plant.theta", "to": "controller.x[7]"},
                                 {"from": "plant.omega", "to": "controller.x[2]"}]}},
     "measurement.fields[1].to", "no variable 'x[7]'"),
    ({"measurement": {"fields": [{"role": "sequence", "type": "uint32"},
                                 {"from": "plant.theta", "to": "controller.u"},
                                 {"from": "plant.omega", "to": "controller.x[2]"}]}},
     "measurement.fields[1].to", "controller.u is an output, not an input"),
    ({"measurement": {"fields": [{"role": "sequence", "type": "uint32"},
                                 {"from": "plant.theta", "to": "controller.x[1]"}]}},
     "measurement.fields", "plant.omega -> controller.x[2]"),
    ({"period_s": 5e-5}, "period_s", "shorter than"),
])
def test_a_rig_file_wrong_for_its_fmus_is_one_line_and_exit_2(tmp_path, change, key, words):
    done = subprocess.run(hosmc("rig", rig_file(tmp_path, **change), "--out", tmp_path / "out"),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and f": {key}: " in done.stderr and words in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and not (tmp_path / "out").exists()


@pytest.mark.integration
def test_a_port_in_use_is_one_line_and_exit_2(tmp_path):
    port = free_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", port))
        done = subprocess.run(hosmc("rig", rig_file(tmp_path, controller_port=port), "--out", tmp_path / "out"),
                              capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr
    assert f"transport.controller: 127.0.0.1:{port} is in use" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


@pytest.mark.integration
def test_a_bench_that_never_answers_ends_the_controller_with_a_reason(tmp_path):
    rig = rig_file(tmp_path, start_timeout_s=1.0)
    done = subprocess.run(hosmc("rig", rig, "--out", tmp_path / "out"), capture_output=True, text=True, timeout=300,
                          env={**os.environ})
    assert done.returncode == 1 and "no measurement frame from the bench" in done.stderr
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["completed"] is False


@pytest.mark.integration
def test_a_controller_that_never_answers_is_reported_once_and_ends_the_bench(tmp_path):
    done = subprocess.run(hosmc("rig-plant", rig_file(tmp_path, start_timeout_s=1.0), "--out", tmp_path / "out"),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 1 and "no control frame from the controller" in done.stderr
    assert done.stderr.count("refuses datagrams") == 1  # one line, however many frames were refused
    summary = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert summary["frames"]["refused_sends"] > 10


@pytest.mark.integration
def test_more_overruns_than_allowed_end_the_run_with_exit_4(tmp_path):
    rig = rig_file(tmp_path, period_s=1e-4)  # 0.1 ms: this loop's p99 is above it on a shared 2-core machine
    bench = start("rig-plant", rig, "--out", tmp_path / "bench", "--duration", 30)
    status, text = finish(start("rig", rig, "--out", tmp_path / "controller", "--duration", 30, "--max-overruns", 0))
    bench.send_signal(signal.SIGTERM)
    finish(bench)
    assert status == 4, text
    summary = json.loads((tmp_path / "controller" / "metrics.json").read_text())
    assert summary["stopped"] == "1 deadline overruns, more than the 0 allowed" and summary["steps"] < 300000


def test_os_refusals_of_cpu_and_priority_are_one_line_each():
    from hosmc.rig.timing import pin

    before = os.sched_getaffinity(0)
    notes = pin(4096, 0)  # no such core; SCHED_FIFO has no priority 0
    assert len(notes) == 2 and notes[0].startswith("--cpu 4096 refused by the OS")
    assert notes[1].startswith("--rt-priority 0 refused by the OS") and "normal priority" in notes[1]
    assert os.sched_getaffinity(0) == before
