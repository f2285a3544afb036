"""The `hosmc` command line (also `python -m hosmc`): it parses, runs one module's function, prints and
chooses the exit status."""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from hosmc import __version__
from hosmc.errors import DeadlineOverruns, ScenarioError
from hosmc.studies.limits import RUN_TIMEOUT_S


def _fmu_dir(args) -> Path:
    """--fmu-dir if given, else the one folder every command shares (built-in FMUs are built once, by content)."""
    from hosmc.api import default_fmu_dir

    return Path(args.fmu_dir) if args.fmu_dir else default_fmu_dir()


def _add_fmu_dir(parser) -> None:
    parser.add_argument("--fmu-dir", help="where the built-in FMUs are (built there if missing or stale; default "
                                          "$HOSMC_FMU_DIR, else ~/.cache/hosmc/fmus/<interpreter>/, shared by "
                                          "every command)")
    parser.add_argument("--native", action="store_true", help="every built-in FMU as its native (C) build, "
                        "whatever the scenario's `implementation` says")


def _cmd_build(args) -> int:
    from hosmc.builder.native import build_native
    from hosmc.builder.package import CONTROLLER, build_controller, build_plant
    from hosmc.config.catalog import PLANTS
    from hosmc.progress import bar

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.target and not args.native:
        raise ScenarioError("(command line)", "--target", "cross builds are of the native FMUs: add --native")
    targets = tuple(args.target or ())
    if args.native:
        makers = [lambda name=name: build_native(name, out / f"{name}.fmu", args.n, targets, args.fmi)
                  for name in (CONTROLLER, *PLANTS)]
    else:
        makers = [lambda: build_controller(out, args.n, fmi=args.fmi),
                  *(lambda name=name: build_plant(out, name, args.fmi) for name in PLANTS)]
    with bar(len(makers), "build", args.progress, unit="FMU") as shown:
        paths = []
        for make in makers:
            paths.append(make())
            shown.update()
    for path in paths:
        print(path)
    return 0


def _add_progress(parser) -> None:
    """The one progress flag of every long command (default: shown when stderr is a terminal)."""
    from hosmc.progress import default_enabled

    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=default_enabled(),
                        help="show progress with an ETA on stderr (default: when stderr is a terminal)")


EXIT_FELL = 3  # the run completed, but the plant reported that it fell
EXIT_OVERRUNS = 4  # a real-time run missed more deadlines than --max-overruns allows


CLI_NAMES = {"parameters": "--set {}", "stop_time": "--stop-time", "step_size": "--step-size", "record": "--record"}


def _check_run_options(args) -> None:
    """Options that make no sense together are refused before anything runs."""
    if args.real_time and args.engine == "libcosim":
        raise ScenarioError("(command line)", "--real-time", "the libcosim engine does not pace its steps; "
                                                             "use --engine fmpy for real time")
    if args.max_overruns is not None and not args.real_time:
        raise ScenarioError("(command line)", "--max-overruns", "goes with --real-time")
    if args.max_overruns is not None and args.max_overruns < 0:
        raise ScenarioError("(command line)", "--max-overruns", f"must be 0 or more, got {args.max_overruns}")
    if not (math.isfinite(args.rt_factor) and args.rt_factor > 0):
        raise ScenarioError("(command line)", "--rt-factor", f"must be a finite positive number, got {args.rt_factor}")


def _cmd_run(args) -> int:
    """Parse, run (results.write_run: the one code path of `hosmc.run` too), print, choose the exit status."""
    from hosmc.api import with_changes
    from hosmc.config.scenario import load_scenario
    from hosmc.results import write_run
    from hosmc.runner import prepare_run

    _check_run_options(args)
    scenario = with_changes(load_scenario(args.scenario), _settings(args.set), args.stop_time, args.step_size,
                            args.record.split(",") if args.record else None, names=CLI_NAMES, where="(command line)")
    out = Path(args.out) if args.out else Path("hosmc_runs") / Path(scenario.path).stem
    out.mkdir(parents=True, exist_ok=True)
    fmu_dir, pacer = _fmu_dir(args), None
    if args.real_time:
        from hosmc.master.observers import RealTimePacer

        pacer = RealTimePacer(args.rt_factor, busy_wait=not args.rt_sleep, max_overruns=args.max_overruns)
    prepared = prepare_run(scenario, fmu_dir, progress=args.progress, pacer=pacer)  # every check, no FMU code run
    print("running FMUs (an FMU is code: run only FMUs you trust): "
          + ", ".join(f"{slave.name} = {slave.fmu_path}" for slave in prepared.execution.slaves), file=sys.stderr)
    try:
        written = write_run(prepared, out, fmu_dir, engine=args.engine, pacer=pacer)
    except OSError as err:
        print(f"error: {out}: the results could not be written ({err.strerror or err}); the results of earlier "
              "runs in this folder are kept", file=sys.stderr)
        return 1
    summary, rows, result = written.summary, written.rows, written.result
    if "real_time" in summary:
        rt = summary["real_time"]
        print(f"real time x{args.rt_factor:g}: {rt['overruns']} deadline overruns in {result.steps} steps; "
              f"controller doStep p50 {rt['do_step_us'].get('p50', 0):.1f} us, p99 "
              f"{rt['do_step_us'].get('p99', 0):.1f} us, max {rt['do_step_us'].get('max', 0):.1f} us")
    for key, value in summary["metrics"].items():
        print(f"{key:>16} = {value:.6g}")
    print(f"wrote {out / 'result.csv'} ({rows} rows) and {out / 'metrics.json'}")
    if args.plot and rows > 1:
        from hosmc.studies.plots import response_figure

        print(f"wrote {response_figure(out / 'result.csv', scenario, summary.get('units', {}), out / 'response.png')}")
    if not summary["completed"]:
        where = f"at t = {result.stopped_at_s:.6g} s" if result.stopped_at_s is not None else "after the run"
        print(f"error: the run stopped {where}: {summary['error']}; the {rows} rows recorded until then are "
              "in result.csv", file=sys.stderr)
        if isinstance(result.failure, DeadlineOverruns):
            return EXIT_OVERRUNS
        return 130 if isinstance(result.failure, KeyboardInterrupt) or "Ctrl-C" in summary["error"] else 2
    if "real_time" in summary and summary["real_time"]["overruns"] > 0.01 * max(result.steps, 1):
        print(f"warning: {summary['real_time']['overruns']} of {result.steps} steps missed their deadline (the "
              "run is not real time on this machine; --max-overruns N makes that an error)", file=sys.stderr)
    if "verdict" in summary:
        print(f"verdict: the plant fell: {summary['verdict']['signal']} became true at t = "
              f"{summary['verdict']['at_s']:.6g} s (results written; exit status {EXIT_FELL})", file=sys.stderr)
        return EXIT_FELL
    return 0


def _settings(items: list[str] | None) -> dict:
    """--set instance.parameter=value, the value read as TOML (2, 2.5, true), else as a name (law=PID)."""
    import tomllib

    settings = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        try:
            value = tomllib.loads(f"v = {text}")["v"] if sep and name else None
        except tomllib.TOMLDecodeError:
            value = text.strip() if sep and name and text.strip().replace("-", "").isalnum() else None
        if value is None or isinstance(value, (dict, list)):
            raise ScenarioError("(command line)", f"--set {item}", "must be instance.parameter=VALUE with a number, "
                                                                   "true/false or a law's name as VALUE")
        settings[name.strip()] = value
    return settings


def _cmd_export_ssp(args) -> int:
    from hosmc.config.scenario import load_scenario
    from hosmc.interop.ssp import write_ssp
    from hosmc.runner import fmu_paths, with_items_of

    scenario = load_scenario(args.scenario)
    if not args.out.strip():
        raise ScenarioError("(command line)", "--out", "is empty: give FILE.ssp (zipped) or a folder (unpacked)")
    out = Path(args.out)
    if out.exists() and not out.is_dir() and out.suffix != ".ssp":
        raise ScenarioError("(command line)", "--out", f"{out} is a file, and not an .ssp: give FILE.ssp or a folder")
    fmu_dir = _fmu_dir(args)
    from hosmc.interop.ssp import stepping_note, unexported

    left = unexported(scenario)
    if left:
        print(f"note: the SSP cannot carry {', '.join(left)} of {scenario.path}: an SSP tool runs the system without "
              "them", file=sys.stderr)
    if stepping_note(scenario):
        print(f"note: {stepping_note(scenario)}", file=sys.stderr)
    # the controller as the build whose law is an Integer: libcosim, the SSP tool this is tested with, drops
    # FMI 2.0 Enumeration variables
    scenario = with_items_of(scenario, fmu_dir)  # law = "PID": the Integer the SSP's build takes
    print(write_ssp(scenario, fmu_paths(scenario, fmu_dir, enumerations=False), out, fmu_dir))
    return 0


def _study_folder(args) -> Path:
    """--out, or the study folder that --resume names."""
    if args.resume and args.out and Path(args.out) != Path(args.resume):
        raise ScenarioError("(command line)", "--resume", "names the study's folder: give it instead of --out")
    if not (args.out or args.resume):
        raise ScenarioError("(command line)", "--out", "is required (or --resume DIR to continue a study)")
    if args.resume and not Path(args.resume).is_dir():
        raise ScenarioError("(command line)", "--resume", f"{args.resume} is not the folder of a started study")
    return Path(args.resume or args.out)


def _cmd_sweep(args) -> int:
    from hosmc.results import write_csv_atomically
    from hosmc.studies.sweep import load_sweep, most_common_error, plot_sweep, run_sweep, summary_lines

    sweep = load_sweep(args.sweep)
    out = _study_folder(args)
    out.mkdir(parents=True, exist_ok=True)
    frame = run_sweep(sweep, _fmu_dir(args), workers=args.workers, scheduler=args.scheduler,
                      progress=args.progress, journal=out / "runs.jsonl", resume=bool(args.resume),
                      overwrite=args.overwrite, run_timeout_s=args.run_timeout)
    write_csv_atomically(frame, out / "runs.csv")
    plots = plot_sweep(frame, sweep, out)
    for line in summary_lines(frame):
        print(line)
    print(f"wrote {out / 'runs.csv'} ({len(frame)} runs)" + "".join(f", {p.name}" for p in plots))
    if len(frame) and not (frame["status"] == "ok").any():
        print(f"error: every run failed; the most common error, in {most_common_error(frame)}", file=sys.stderr)
        return 1
    return 0


def _cmd_compare(args) -> int:
    from hosmc.studies.compare import compare
    from hosmc.studies.matched import checked_choice

    args.tasks, args.laws = checked_choice(args.tasks, args.laws)
    out = _study_folder(args)
    frame = compare(out, _fmu_dir(args), workers=args.workers, search=not args.no_search,
                    resume=bool(args.resume), progress=args.progress, trials=args.trials,
                    montecarlo_samples=args.montecarlo_samples, overwrite=args.overwrite,
                    run_timeout_s=args.run_timeout, seeds=args.seeds, tasks=tuple(args.tasks), contenders=args.laws)
    print(f"wrote {out / 'compare.csv'}, {out / 'tradeoff.png'}" + ("" if args.no_search else
                                                                 f", {out / 'matched.csv'}, {out / 'montecarlo.csv'}"))
    return 0 if (frame["status"] == "ok").all() else 2


def _cmd_tune(args) -> int:
    from hosmc.studies.tune import tune

    params = [p.strip() for p in args.params.split(",") if p.strip()] if args.params else None
    out = _study_folder(args)
    table = tune(args.scenario, out, _fmu_dir(args), trials=args.trials, budget_tv=args.budget_tv,
                 objective=args.objective, params=params, workers=args.workers, scheduler=args.scheduler,
                 seed=args.seed, batch=args.batch, progress=args.progress, plots=not args.no_plots,
                 resume=bool(args.resume), overwrite=args.overwrite, run_timeout_s=args.run_timeout)
    start = table.iloc[0]
    ok = table[table["status"] == "ok"]
    best = ok.loc[ok["objective"].idxmin()] if len(ok) else None
    counts = ", ".join(f"{n} {s}" for s, n in table["status"].value_counts().items())
    print(f"{len(table)} trials ({counts})")
    print(f"start (trial 0): {args.objective} {start['objective']:.5g} at TV(u)/s {start['tv_u_per_s']:.4g}"
          f" [{start['status']}]")
    if best is not None:
        print(f"best (trial {int(best['trial'])}): {args.objective} {best['objective']:.5g} at TV(u)/s "
              f"{best['tv_u_per_s']:.4g}: " + ", ".join(f"{k} = {best[k]:.4g}" for k in table.attrs["space"]))
    print(f"wrote {out / 'trials.csv'}, {out / 'best.toml'}" + ("" if args.no_plots else
                                                              f", {out / 'convergence.png'}, {out / 'response.png'}"))
    return 0 if best is not None else 2


def _cmd_reproduce(args) -> int:
    from hosmc.studies.reproduce import reproduce

    frame = reproduce(Path(args.out), _fmu_dir(args), plots=not args.no_plots, progress=args.progress)
    return 0 if bool(frame["completed"].all()) else 2


def _cmd_metrics(args) -> int:
    from hosmc.config.scenario import load_scenario
    from hosmc.results import columns_beside, metrics_columns, scoring_columns, strict
    from hosmc.studies.metrics import metrics_from_csv

    known = metrics_columns(load_scenario(args.scenario).metrics) if args.scenario else \
        columns_beside(Path(args.result))
    chosen = scoring_columns(known, args.output, args.control, args.settle_band)
    if chosen is None:
        raise ScenarioError("(command line)", "--output", f"which columns of {args.result}? No metrics.json beside it "
                            "names them: give --scenario SCENARIO (its [metrics] or connections), or --output and "
                            "--control")
    metrics, _ = metrics_from_csv(Path(args.result), **chosen)
    if args.json:
        print(json.dumps(strict(metrics), indent=2, allow_nan=False))
    else:
        for key, value in metrics.items():
            print(f"{key:>16} = {value:.6g}")
    return 0


def _cmd_params(args) -> int:
    """Every variable of an FMU (a built-in one by name, built if needed, or a file): what a scenario may set."""
    from hosmc.config.catalog import BUILTIN_FMUS
    from hosmc.config.scenario import did_you_mean
    from hosmc.master.slave import named_variables
    from hosmc.runner import builtin_fmu_path

    if args.fmu in BUILTIN_FMUS:
        path = builtin_fmu_path(_fmu_dir(args), args.fmu, args.n, fmi=args.fmi)
    else:
        path = Path(args.fmu)
        if not path.is_file():
            raise ScenarioError("(command line)", "FMU", f"{args.fmu} is no file and no built-in FMU"
                                + did_you_mean(args.fmu, BUILTIN_FMUS) + " (`hosmc list` shows the built-in ones)")
    rows = []
    for name, v in named_variables(path).items():
        if args.causality and v.causality != args.causality:
            continue
        items = getattr(getattr(v, "declaredType", None), "items", None) or ()
        rows.append({"name": name, "causality": v.causality, "variability": v.variability, "type": v.type,
                     "unit": v.unit or getattr(getattr(v, "declaredType", None), "unit", None) or "",
                     "start": v.start if v.start is not None else "", "min": v.min if v.min is not None else "",
                     "max": v.max if v.max is not None else "",
                     "items": ", ".join(f"{i.value} = {i.name}" for i in items),
                     "description": v.description or ""})
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{path} ({len(rows)} variables)")
    for r in rows:
        span = f"[{r['min']}, {r['max']}]" if r["min"] != "" or r["max"] != "" else ""
        unit = f" {r['unit']}" if r["unit"] else ""
        print(f"  {r['name']:<24} {r['causality']:<10} {r['variability']:<10} {r['type']:<11} "
              f"start {str(r['start']) + unit:<14} {span:<16} {r['description']}"
              + (f" ({r['items']})" if r["items"] else ""))
    return 0


def _cmd_list(args) -> int:
    """What is built in: scenarios, sweeps, FMUs, and the controller's laws by number and name; with an FMU,
    its variables (`hosmc params`)."""
    if args.fmu:
        args.causality, args.n, args.fmi, args.json = None, 2, 2, False
        return _cmd_params(args)
    from hosmc.config.catalog import BUILTIN_FMUS
    from hosmc.config.scenario import builtin_scenarios, read_toml
    from hosmc.fmu_src.laws import LAWS
    from hosmc.studies.sweep import BUILTIN_SWEEPS

    print("scenarios (hosmc run NAME):")
    for path in builtin_scenarios():
        print(f"  {path.stem:<12} {read_toml(path).get('description', '')}")
    print("sweeps (hosmc sweep NAME):")
    for path in sorted(BUILTIN_SWEEPS.glob("*.toml")):
        print(f"  {path.stem}")
    from hosmc.rig.config import builtin_rigs

    print("rigs (hosmc rig NAME, hosmc rig-plant NAME):")
    for path in builtin_rigs():
        print(f"  {path.stem:<12} {read_toml(path).get('description', '')}")
    print("FMUs (fmu = NAME in a scenario):")
    for name, fmu in BUILTIN_FMUS.items():
        print(f"  {name:<12} {fmu.summary}")
    print("laws (controller parameter law):")
    for law in LAWS:
        print(f"  {law.number} = {law.name:<14} {law.summary}")
    return 0


def _cmd_rig(args) -> int:
    """Either side of a rig: the controller (`hosmc rig`) or the bench (`hosmc rig-plant`)."""
    from hosmc.rig.side import open_rig

    rig, paths = open_rig(args.rig, _fmu_dir(args), "python" if args.python else "native")
    role = "controller" if args.command == "rig" else "bench"
    out = Path(args.out) if args.out else Path("hosmc_rigs") / rig.name / role
    if args.command == "rig":
        from hosmc.rig.controller import run_controller as run_side
    else:
        from hosmc.rig.bench import run_bench as run_side
    status = run_side(rig, paths, out, args.lockstep, args.duration, True if args.busy_wait else None, args.cpu,
                      args.rt_priority, args.max_overruns)
    summary = json.loads((out / "metrics.json").read_text())
    print(f"results in {out}", file=sys.stderr)
    frames, timing = summary["frames"], summary["timing"]
    print(f"{summary['steps']} steps; frames: {frames['fresh']} fresh, {frames['lost']} lost, {frames['duplicate']} "
          f"repeated, {frames['out_of_order']} late, {frames['wrong_size']} wrong size, {frames['non_finite']} "
          f"non-finite; overruns {timing['overruns']}")
    for event in summary.get("failsafe", {}).get("events", []):
        print(f"  fail-safe {event['event']} at t = {event['time_s']:.6g} s: {event['reason']}")
    return status


def _add_study_options(parser, out_help: str, resume_help: str, what: str) -> None:
    """The options every study shares: where it writes, how it continues or starts again, its run time limit."""
    parser.add_argument("--out", help=out_help)
    parser.add_argument("--resume", metavar="DIR", help=resume_help)
    parser.add_argument("--overwrite", action="store_true", help=f"start again in a folder that holds {what}")
    parser.add_argument("--run-timeout", type=_positive_seconds, default=RUN_TIMEOUT_S, metavar="S",
                        help=f"a run still going after S s is killed with its worker and recorded as timed out "
                             f"(default {RUN_TIMEOUT_S:g})")


def _names(text: str) -> list[str]:
    """An option's comma-separated names (checked against what they name where they are used)."""
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"must name at least one, got {text!r}")
    return names


def _positive_count(text: str) -> int:
    """An option's whole number, at least 1 (argparse says which option otherwise)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text}")
    return value


def _positive_seconds(text: str) -> float:
    """An option's value in seconds: finite and positive (argparse says which option otherwise)."""
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite positive number of seconds, got {text}")
    return value


def make_parser() -> argparse.ArgumentParser:
    formatter = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(
        prog="hosmc", formatter_class=formatter,
        description="ARBFNN-CROSMC higher-order sliding-mode controller as an FMI 2.0 and 3.0 co-simulation FMU, "
                    "its cart-pole benchmark and an fmpy master.",
        epilog="example:\n  hosmc reproduce --out results")
    parser.add_argument("--version", action="version", version=f"hosmc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("list", help="the built-in scenarios, sweeps, FMUs and laws", formatter_class=formatter,
                       epilog="examples:\n  hosmc list\n  hosmc list ArbfnnHosmc   (its variables: hosmc params)")
    p.add_argument("fmu", nargs="?", help="an FMU (built-in name or file): list its variables, as `hosmc params`")
    _add_fmu_dir(p)
    p.set_defaults(func=_cmd_list)

    p = sub.add_parser("params", help="every variable of an FMU: causality, variability, type, unit, start, "
                       "range, description", formatter_class=formatter,
                       epilog="examples:\n  hosmc params ArbfnnHosmc --causality parameter\n"
                              "  hosmc params my_plant.fmu --json")
    p.add_argument("fmu", help="a built-in FMU by name (ArbfnnHosmc, CartPole, Duffing) or a .fmu file")
    p.add_argument("--causality", choices=("parameter", "input", "output", "local", "independent"),
                   help="only the variables of this causality")
    p.add_argument("--n", type=int, default=2, help="the controller's system order, for the built-in ArbfnnHosmc")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2, help="FMI version of a built-in FMU (default 2)")
    p.add_argument("--json", action="store_true", help="print JSON")
    _add_fmu_dir(p)
    p.set_defaults(func=_cmd_params)

    p = sub.add_parser("build", help="build ArbfnnHosmc.fmu and the plant FMUs (CartPole.fmu, Duffing.fmu)",
                       formatter_class=formatter,
                       epilog="examples:\n  hosmc build --out fmus --n 2\n  hosmc build --out fmus3 --fmi 3\n"
                              "  hosmc build --out rig --native --target win64 --target aarch64-linux")
    p.add_argument("--out", required=True, help="folder to write the FMUs to")
    p.add_argument("--n", type=int, default=2, help="system order of the controller FMU (default 2)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                   help="FMI version of the FMUs: 2 (default) or 3 (docs/guide.md: which version for which tool)")
    p.add_argument("--native", action="store_true", help="native FMUs: C, with their sources, no Python at run "
                   "time (FMI 2.0 or, with --fmi 3, 3.0)")
    p.add_argument("--target", action="append", choices=("win64", "aarch64-linux"),
                   help="with --native: also a binary for this platform, cross-compiled (repeatable; needs Debian's "
                        "gcc-mingw-w64-x86-64 or gcc-aarch64-linux-gnu)")
    _add_progress(p)
    p.set_defaults(func=_cmd_build)

    p = sub.add_parser("run", help="run one scenario file in the fmpy master", formatter_class=formatter,
                       epilog="examples:\n  hosmc run T1_arbfnn --out out/t1\n"
                              "  hosmc run my_scenario.toml --out out/mine --fmu-dir fmus")
    p.add_argument("scenario", help="a scenario .toml file, or a built-in one by name (T1_arbfnn ... T4_pid)")
    p.add_argument("--out", help="folder for result.csv and metrics.json (default hosmc_runs/SCENARIO)")
    p.add_argument("--set", action="append", metavar="INST.PARAM=VALUE",
                   help="set a parameter, e.g. --set controller.k_2=100 (repeatable)")
    p.add_argument("--stop-time", type=float, help="simulated end time, s (default: the scenario's)")
    p.add_argument("--step-size", type=float, help="communication step, s (default: the scenario's)")
    p.add_argument("--record", help="record only these outputs besides the connected ones, e.g. "
                                    "plant.theta,controller.u")
    p.add_argument("--plot", action="store_true", help="also write response.png: y and y_d, u, disturbances marked")
    _add_fmu_dir(p)
    _add_progress(p)
    p.add_argument("--real-time", action="store_true",
                   help="pace every step to the wall clock; report overruns and doStep latency percentiles")
    p.add_argument("--rt-factor", type=float, default=1.0, help="with --real-time: simulated s per wall s")
    p.add_argument("--max-overruns", type=int, metavar="N",
                   help=f"with --real-time: end the run after more than N missed deadlines (exit status "
                        f"{EXIT_OVERRUNS}); default: no limit, a warning above 1 %% of the steps")
    p.add_argument("--rt-sleep", action="store_true",
                   help="with --real-time: sleep between steps instead of spinning (frees the core, more jitter)")
    p.add_argument("--engine", choices=("fmpy", "libcosim"), default="fmpy",
                   help="fmpy: our master (default); libcosim: the exported SSP in libcosim (Jacobi only; "
                        "records the metrics' columns)")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("export-ssp", help="export a scenario's system as an SSP package",
                       formatter_class=formatter,
                       epilog="examples:\n  hosmc export-ssp T1_arbfnn --out t1.ssp\n"
                              "  hosmc export-ssp my.toml --out my_ssp_folder --fmu-dir fmus")
    p.add_argument("scenario", help="a scenario .toml file or a built-in name")
    p.add_argument("--out", required=True, help="FILE.ssp (zipped) or a folder (unpacked SSP)")
    _add_fmu_dir(p)
    p.set_defaults(func=_cmd_export_ssp)

    p = sub.add_parser("sweep", help="parameter sweeps and Monte Carlo studies on Dask", formatter_class=formatter,
                       epilog="examples:\n  hosmc sweep montecarlo_uncertainty --out mc --workers 2\n"
                              "  hosmc sweep stability_map --out map --scheduler tcp://127.0.0.1:8786")
    p.add_argument("sweep", help="a sweep .toml file, or a built-in one (montecarlo_uncertainty, stability_map)")
    _add_study_options(p, "folder for runs.csv (and runs.jsonl, the journal of finished runs) and the plots",
                       "continue the study in DIR: run only the runs its journal lacks", "a study")
    p.add_argument("--workers", type=int, default=2, help="worker processes of the local Dask cluster (default 2)")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://HOST:8786")
    _add_fmu_dir(p)
    _add_progress(p)
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("compare", help="every law on T1-T4, and the matched comparison (every law tuned alike)",
                       formatter_class=formatter, epilog="example:\n  hosmc compare --out compare --workers 2")
    _add_study_options(p, "folder for compare.csv, tradeoff.png, matched.csv (and the journals)",
                       "continue the comparison in DIR: only the runs not journalled (the table's, and every "
                       "search's trials)", "a comparison")
    p.add_argument("--workers", type=int, default=2, help="Dask worker processes (default 2)")
    _add_fmu_dir(p)
    p.add_argument("--no-search", action="store_true", help="skip the matched comparison (the tuned searches)")
    p.add_argument("--trials", type=_positive_count, default=120, help="trials per law, noise level and seed "
                   "(default 120, from which the medians over the seeds stop falling: matched_convergence.csv; "
                   "40 for a quick look that measures the search's effort as much as the laws)")
    p.add_argument("--seeds", type=_positive_count, default=5, help="independent tuner seeds per law and noise "
                   "level (default 5): the table reports the spread over them and claims a winner only where its "
                   "interval does")
    p.add_argument("--montecarlo-samples", type=int, default=30,
                   help="random plants of the Monte Carlo check of the winners (default 30; 0 skips it)")
    p.add_argument("--tasks", type=_names, default=["T1"], metavar="T1,T2,...",
                   help="the matched comparison's tasks, comma-separated, of T1, T2, T3, duffing (default T1; the "
                   "Monte Carlo check is T1's)")
    p.add_argument("--laws", type=_names, default=None, metavar="LAW,...",
                   help="the matched comparison's contenders, comma-separated (default every one; ESO-STA, the "
                   "reference of every ratio, is added when missing)")
    _add_progress(p)
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("tune", help="tune a scenario's controller gains (optuna on Dask) within a TV(u)/s budget",
                       formatter_class=formatter,
                       epilog="examples:\n  hosmc tune duffing_arbfnn --out tuned --trials 40 --workers 2\n"
                              "  hosmc tune duffing_arbfnn --resume tuned --trials 40 --workers 2")
    p.add_argument("scenario", help="a scenario .toml file, or a built-in one by name")
    _add_study_options(p, "folder for trials.csv, best.toml, convergence.png, response.png",
                       "continue the tuning in DIR: the trials its journal holds are not run again (same scenario, "
                       "seed and options)", "a tuning")
    p.add_argument("--trials", type=int, default=40, help="trials, the scenario's own gains first (default 40)")
    p.add_argument("--budget-tv", type=float, help="chattering budget: TV(u)/s at most this (default: trial 0's)")
    p.add_argument("--objective", choices=("IAE", "ITAE", "ISE"), default="IAE", help="what to minimize")
    p.add_argument("--params", help="comma-separated controller parameters to tune (default: the law's space)")
    p.add_argument("--seed", type=int, default=0, help="the optimizer's seed (default 0): same seed, same trials")
    p.add_argument("--batch", type=int, default=8,
                   help="trials asked at a time (default 8; results do not depend on --workers)")
    p.add_argument("--workers", type=int, default=2, help="worker processes of the local Dask cluster (default 2)")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://HOST:8786")
    p.add_argument("--no-plots", action="store_true", help="skip convergence.png and response.png")
    _add_fmu_dir(p)
    _add_progress(p)
    p.set_defaults(func=_cmd_tune)

    p = sub.add_parser("reproduce", help="the paper's Tables 1-4 for PID, DrSMC and ARBFNN-CrSMC",
                       formatter_class=formatter, epilog="example:\n  hosmc reproduce --out results")
    p.add_argument("--out", default="results", help="folder for tables.csv and the PNG figures (default results)")
    _add_fmu_dir(p)
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    _add_progress(p)
    p.set_defaults(func=_cmd_reproduce)

    for command, text in (("rig", "run the controller against a test bench over UDP at a fixed period"),
                          ("rig-plant", "serve a plant FMU as a UDP test bench (the rig's other side)")):
        p = sub.add_parser(command, help=text, formatter_class=formatter,
                           epilog=f"examples:\n  hosmc {command} cartpole_udp\n"
                                  f"  hosmc {command} my_rig.toml --lockstep --out out/rig")
        p.add_argument("rig", help="a rig .toml file, or a built-in one by name (cartpole_udp)")
        p.add_argument("--out", help="folder for result.csv, trace.csv and metrics.json (default "
                                     "hosmc_rigs/RIG/controller or bench)")
        p.add_argument("--duration", type=_positive_seconds, metavar="S", help="seconds to run (default: the rig's)")
        p.add_argument("--lockstep", action="store_true", help="one step per frame of the other side, no clock "
                       "(both sides): the loop over the socket computes what `hosmc run` computes")
        p.add_argument("--python", action="store_true", help="the Python (pythonfmu) FMU instead of the native one")
        p.add_argument("--busy-wait", action="store_true", help="spin to each deadline instead of sleeping")
        p.add_argument("--cpu", type=int, metavar="N", help="pin the loop to core N")
        p.add_argument("--rt-priority", type=int, metavar="P", help="SCHED_FIFO priority P (1-99), if the OS allows")
        p.add_argument("--max-overruns", type=int, metavar="N",
                       help=f"end the run after more than N missed deadlines (exit status {EXIT_OVERRUNS})")
        _add_fmu_dir(p)
        p.set_defaults(func=_cmd_rig)

    p = sub.add_parser("metrics", help="the metrics of a saved result.csv", formatter_class=formatter,
                       epilog="examples:\n  hosmc metrics out/t1/result.csv --json\n"
                              "  hosmc metrics elsewhere.csv --scenario T1_arbfnn")
    p.add_argument("result", help="a result.csv written by `hosmc run`")
    p.add_argument("--scenario", help="the scenario the run came from: its [metrics] (or connections) name the "
                                      "columns (default: the metrics.json beside RESULT)")
    p.add_argument("--output", help="the controlled output column (default: the scenario's)")
    p.add_argument("--control", help="the control column (default: the scenario's)")
    p.add_argument("--settle-band", type=float, help="settling band, relative (default: the scenario's, 0.02)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_metrics)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:  # Ctrl-C at any point, imports included: one line and 130, never a traceback
        from hosmc.errors import BuildError
        from hosmc.studies.metrics import ResultFileError

        args = make_parser().parse_args(argv)
        try:
            if getattr(args, "native", False) and args.func is not _cmd_build:
                from hosmc.runner import use_native

                use_native()
            return args.func(args)
        except (ScenarioError, ResultFileError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        except (BuildError, FileNotFoundError) as err:  # user-facing failures; anything else is a bug: a traceback
            print(f"error: {err.args[0] if err.args else err}", file=sys.stderr)
            return 2
        except OSError as err:  # a folder that cannot be made or written (read-only, full, a file in the way)
            if isinstance(err, BrokenPipeError):
                raise
            where = f"{err.filename}: " if err.filename else ""
            print(f"error: {where}{err.strerror or err}: the results cannot be written there; results written "
                  "before are kept", file=sys.stderr)
            return 1
    except KeyboardInterrupt:
        print("interrupted (Ctrl-C); results committed before this point are kept", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `hosmc list | head`: the reader left; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
