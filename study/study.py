"""The efficiency study, end to end.

    python -m study [--quick] [--scheduler ADDRESS] [--workers N] [--out DIR]

(from the repository root, with the project's .venv python.)  Runs the four
strategies over the full duty cycle, then the parameter sweep on Dask
(a LocalCluster of N worker processes, default one per core, or the
scheduler at ADDRESS), and writes DIR/report.md (default out/study) with
its PNG figures and DIR/metrics.json (every run's metrics).  --quick uses
the 9 s cycle and a 16-run sweep instead of the 84 s cycle and 130 runs.
"""

import argparse
import json
import os
import pathlib
import sys
import time

from . import duty_cycle, report, runner, sweep

DEFAULT_OUT = runner.ROOT / "out" / "study"
STRATEGIES = ("a", "b", "c", "d")


def main_runs(cycle, fmus=None, progress=print):
    """The four strategies on `cycle`, with their time series."""
    results = {}
    for s in STRATEGIES:
        r = runner.run(runner.Case(s, cycle), fmus)
        results[s] = r
        m = r.metrics
        if progress:
            progress(f"  {m['label']:<34s} efficiency {100 * m['efficiency']:5.1f} %, speed error "
                     f"{m['speed_rms']:5.2f} rad/s RMS, {m['wall_time']:.2f} s")
    return results


def sweep_cases(quick):
    if quick:
        return sweep.grid("short", loads=(20.0, 60.0), speeds=(0.5, 1.0))
    return sweep.grid("full") + sweep.dynamics_grid("full")


def write_outputs(out, results, sweep_metrics, context):
    out.mkdir(parents=True, exist_ok=True)
    M = {s: r.metrics for s, r in results.items()}
    figures = {}
    for key, fn in (("speed", report.plot_speed), ("pressures", report.plot_pressures),
                    ("losses", report.plot_losses)):
        fn(results, out / f"{key}.png")
        figures[key] = f"{key}.png"
    if any("error" not in m and m.get("tag") == "load-speed" for m in sweep_metrics):
        report.plot_sweep(sweep_metrics, out / "sweep.png")
        figures["sweep"] = "sweep.png"
    if report.plot_dynamics(sweep_metrics, out / "sweep_dynamics.png"):
        figures["dynamics"] = "sweep_dynamics.png"
    report.write(out / "report.md", M, sweep_metrics, figures, context)
    (out / "metrics.json").write_text(json.dumps({"main": M, "sweep": sweep_metrics}, indent=1, default=str))
    return out / "report.md"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m study", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the 9 s cycle and a 16-run sweep")
    ap.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (default: a LocalCluster)")
    ap.add_argument("--workers", type=int, metavar="N", help="LocalCluster worker processes (default: cores)")
    ap.add_argument("--out", type=pathlib.Path, default=DEFAULT_OUT, help=f"output directory (default {DEFAULT_OUT})")
    a = ap.parse_args(argv)

    t0 = time.perf_counter()
    cycle = "short" if a.quick else "full"
    missing = [str(p) for p in (runner.fmu_path(k) for k in runner.FMUS) if not p.exists()]
    if missing:
        print("missing FMU(s): " + ", ".join(missing), file=sys.stderr)
        return 2
    print(f"main runs on the {cycle} cycle ({duty_cycle.get(cycle).duration:g} s):")
    try:
        results = main_runs(cycle)
    except runner.FMUError as e:
        print(f"a main run failed, so there is nothing to report:\n{e}", file=sys.stderr)
        return 1

    cases = sweep_cases(a.quick)
    print(f"sweep: {len(cases)} runs on Dask " + (f"at {a.scheduler}" if a.scheduler else
                                               f"(LocalCluster, {a.workers or os.cpu_count()} workers)"))
    t1 = time.perf_counter()
    client, cluster = sweep.client_for(a.scheduler, a.workers)
    try:
        workers = len(client.scheduler_info()["workers"])
        metrics = sweep.run(cases, client)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    sweep_wall = time.perf_counter() - t1

    context = {
        "command": "python -m study" + (" --quick" if a.quick else ""),
        "cycle": duty_cycle.get(cycle),
        "wall": time.perf_counter() - t0,
        "sweep_wall": sweep_wall,
        "n_runs": len(results) + len(cases),
        "workers": (f"{workers} workers at {a.scheduler}" if a.scheduler else f"a LocalCluster of {workers} worker "
                    "processes"),
        "fmus": {p.name: _fmu_id(p) for p in (runner.fmu_path(k) for k in runner.FMUS)},
    }
    path = write_outputs(a.out, results, metrics, context)
    failed = sum(1 for m in metrics if "error" in m)
    print(f"wrote {path} ({time.perf_counter() - t0:.1f} s" + (f", {failed} sweep runs failed" if failed else "") + ")")
    return 1 if failed else 0


def _fmu_id(path):
    from fmpy import read_model_description

    md = read_model_description(str(path))
    return f"GUID {md.guid}"
