"""The efficiency study, end to end.

    python -m study [--quick] [--draws N] [--scheduler ADDRESS] [--workers N] [--out DIR]

(from the repository root, with the project's .venv python.)  With the loss
models of docs/model.md §9 on, runs the five strategies over the duty cycle
and the paper's 20 dm3/min case (with the paper's own open-loop run, with
and without the losses), then on Dask (a LocalCluster of N worker
processes, default one per core, or the scheduler at ADDRESS) the parameter
sweep and the Monte Carlo over the loss coefficients, and writes
DIR/report.md (default out/study) with its PNG figures and DIR/metrics.json
(every run's metrics).  --quick uses the 9 s cycle, a 20-run sweep and 40
draws (200 Monte Carlo runs on the cycle) instead of the 84 s cycle, 158
sweep runs and 200 draws (1000 runs on the cycle).  Both Monte Carlos also
run every draw on the paper's 20 dm3/min case.
"""

import argparse
import json
import os
import pathlib
import sys
import time

from . import analysis, duty_cycle, losses, report, runner, sweep

DEFAULT_OUT = runner.ROOT / "out" / "study"
STRATEGIES = ("a", "b", "c", "d", "e")
PAPER = "paper_20lpm"
DRAWS = {True: 40, False: 200}


def main_runs(cycle, fmus=None, progress=print, strategies=STRATEGIES):
    """The strategies on `cycle` with the nominal loss coefficients, with
    their time series."""
    results = {}
    for s in strategies:
        r = runner.run(runner.Case(s, cycle), fmus)
        results[s] = r
        m = r.metrics
        if progress:
            progress(f"  {m['label']:<52s} wire to load {100 * m['wire_efficiency']:5.1f} %, "
                     f"E_electric {m['E_electric'] / 1e3:7.1f} kJ, speed error {m['speed_rms']:5.2f} rad/s RMS, "
                     f"{m['wall_time']:.2f} s")
    return results


def paper_runs(fmus=None, progress=print):
    """The paper's 20 dm3/min case: its open-loop run without and with the
    losses, and every strategy asked for the same operating point."""
    out = {"paper model": runner.run(runner.Case("p", PAPER, losses=False), fmus),
           "with losses": runner.run(runner.Case("p", PAPER), fmus)}
    if progress:
        for k, r in out.items():
            m = r.metrics
            progress(f"  open loop, {k:<12s} peak p_p {m['peak_pump_pressure'] / 1e5:6.1f} bar, "
                     f"speed at 2 s {_at(r, 2.0):5.1f} rad/s")
    return out, main_runs(PAPER, fmus, progress)


def alternative_runs(cycle, results, fmus=None, progress=print):
    """Each of `losses.alternatives` alone on `cycle`: the strategies it
    touches run again with it, the others' nominal runs kept. Returns rows
    {label, "a-c", "b-c", "c"} of electric energy (J), the nominal first."""
    nominal = {s: r.metrics for s, r in results.items()}

    def row(label, M):
        return {"label": label, "c": M["c"]["E_electric"],
                **{f"{x}-c": M[x]["E_electric"] - M["c"]["E_electric"] for x in ("a", "b")}}

    rows = [row("nominal coefficients", nominal)]
    for label, changes in losses.alternatives(sweep.fmu_variables(fmus)):
        M = dict(nominal)
        for s, params in changes.items():
            M[s] = runner.run(runner.Case(s, cycle, parameters=params, tag="alternative"), fmus,
                              keep_series=False).metrics
        rows.append(row(label, M))
        if progress:
            progress(f"  {label:<68s} (a)-(c) {rows[-1]['a-c'] / 1e3:+6.1f} kJ, "
                     f"(b)-(c) {rows[-1]['b-c'] / 1e3:+6.1f} kJ")
    return rows


def _at(result, t):
    import numpy as np

    s = result.series
    return float(np.interp(t, s["time"], s["motor_speed"]))


def sweep_cases(quick):
    if quick:
        return sweep.grid("short", loads=(20.0, 60.0), speeds=(0.5, 1.0))
    return sweep.grid("full") + sweep.dynamics_grid("full")


def mc_cases(quick, draws=None):
    n = draws or DRAWS[quick]
    cycle = "short" if quick else "full"
    return (sweep.monte_carlo(n, cycle, STRATEGIES, tag="mc")
            + sweep.monte_carlo(n, PAPER, STRATEGIES, tag="mc_paper"))


def write_outputs(out, results, paper, sweep_metrics, mc_cases_, mc_metrics, context, alternatives=None):
    out.mkdir(parents=True, exist_ok=True)
    M = {s: r.metrics for s, r in results.items()}
    paper_open, paper_strategies = paper
    P = {s: r.metrics for s, r in paper_strategies.items()}
    figures = {}
    for key, fn in (("speed", report.plot_speed), ("pressures", report.plot_pressures),
                    ("losses", report.plot_losses)):
        fn(results, out / f"{key}.png")
        figures[key] = f"{key}.png"
    report.plot_paper(paper_open, paper_strategies, out / "paper_20lpm.png")
    figures["paper"] = "paper_20lpm.png"
    if any("error" not in m and m.get("tag") == "load-speed" for m in sweep_metrics):
        report.plot_sweep(sweep_metrics, out / "sweep.png")
        figures["sweep"] = "sweep.png"
    if report.plot_dynamics(sweep_metrics, out / "sweep_dynamics.png"):
        figures["dynamics"] = "sweep_dynamics.png"
    mc = {
        "cycle": analysis.differences(mc_metrics, M, "mc"),
        "paper": analysis.differences(mc_metrics, P, "mc_paper"),
        "cycle_strategies": analysis.per_strategy(mc_metrics, M, "mc"),
        "paper_strategies": analysis.per_strategy(mc_metrics, P, "mc_paper"),
        "sensitivity": {(x, y): analysis.sensitivity(mc_cases_, mc_metrics, x, y, "E_electric", "mc")
                        for x, y in analysis.HEADLINE},
        "draws": len(analysis.by_draw(mc_metrics, "mc")),
        "draws_paper": len(analysis.by_draw(mc_metrics, "mc_paper")),
        "runs": sum(1 for m in mc_metrics if m.get("tag") == "mc"),
        "runs_paper": sum(1 for m in mc_metrics if m.get("tag") == "mc_paper"),
        "failed": [m for m in mc_metrics if "error" in m],
    }
    if report.plot_monte_carlo(mc_metrics, M, out / "monte_carlo.png"):
        figures["mc"] = "monte_carlo.png"
    if report.plot_sensitivity(mc["sensitivity"], out / "mc_sensitivity.png"):
        figures["sensitivity"] = "mc_sensitivity.png"
    md_vars = sweep.fmu_variables()
    report.write(out / "report.md", M, sweep_metrics, figures, context, paper=(paper_open, P), mc=mc,
                 md_vars=md_vars, series=results, alternatives=alternatives)
    (out / "metrics.json").write_text(json.dumps(
        {"main": M, "paper_20lpm": P, "paper_open_loop": {k: r.metrics for k, r in paper_open.items()},
         "sweep": sweep_metrics, "monte_carlo": mc_metrics,
         "monte_carlo_draws": {c.sample: c.parameters for c in mc_cases_ if c.tag == "mc"},
         "monte_carlo_summary": {"cycle": {"-".join(k): v for k, v in mc["cycle"].items()},
                                 "paper": {"-".join(k): v for k, v in mc["paper"].items()}},
         "alternatives": alternatives or []},
        indent=1, default=str))
    return out / "report.md", mc


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m study", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the 9 s cycle, a 20-run sweep and 40 Monte Carlo draws")
    ap.add_argument("--draws", type=int, metavar="N", help="Monte Carlo draws (default 200, --quick 40); each "
                    "runs every strategy on the cycle and on the paper's case")
    ap.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler (default: a LocalCluster)")
    ap.add_argument("--workers", type=int, metavar="N", help="LocalCluster worker processes (default: cores)")
    ap.add_argument("--out", type=pathlib.Path, default=DEFAULT_OUT, help=f"output directory (default {DEFAULT_OUT})")
    a = ap.parse_args(argv)
    # What can be refused is refused before minutes of runs, not after.
    for name, n in (("--draws", a.draws), ("--workers", a.workers)):
        if n is not None and n < 1:
            ap.error(f"{name} must be at least 1, not {n}")
    try:
        a.out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        print(f"cannot write the report to --out {a.out}: {e}", file=sys.stderr)
        return 2

    t0 = time.perf_counter()
    cycle = "short" if a.quick else "full"
    try:
        for k in runner.FMUS:
            runner.check_fmu(k)
    except runner.FMUError as e:
        print(e, file=sys.stderr)
        return 2
    client = cluster = None
    if a.scheduler:
        # A scheduler is reached before the main runs, so that a wrong
        # address costs seconds; a LocalCluster is started only when needed.
        try:
            client, cluster = sweep.client_for(a.scheduler, a.workers)
        except (OSError, ValueError) as e:
            print(f"cannot reach the Dask scheduler at {a.scheduler}: {e}\n(start one with `dask scheduler`, "
                  "or leave out --scheduler for a LocalCluster)", file=sys.stderr)
            return 2
    print(f"main runs on the {cycle} cycle ({duty_cycle.get(cycle).duration:g} s), loss models on:")
    try:
        results = main_runs(cycle)
        print(f"the paper's 20 dm3/min case ({duty_cycle.get(PAPER).duration:g} s):")
        paper = paper_runs()
        print("assumptions the Monte Carlo does not span, one at a time on the cycle:")
        alternatives = alternative_runs(cycle, results)
    except runner.FMUError as e:
        print(f"a main run failed, so there is nothing to report:\n{e}", file=sys.stderr)
        if client is not None:
            client.close()
        return 1

    cases = sweep_cases(a.quick)
    mcc = mc_cases(a.quick, a.draws)
    where = f"at {a.scheduler}" if a.scheduler else f"(LocalCluster, {a.workers or os.cpu_count()} workers)"
    t1 = time.perf_counter()
    if client is None:
        client, cluster = sweep.client_for(None, a.workers)
    try:
        workers = len(client.scheduler_info()["workers"])
        print(f"sweep: {len(cases)} runs on Dask {where}")
        metrics = sweep.run(cases, client)
        sweep_wall = time.perf_counter() - t1
        t2 = time.perf_counter()
        print(f"Monte Carlo: {len(mcc)} runs on Dask {where}")
        mc_metrics = sweep.run(mcc, client, every=max(1, len(mcc) // 20))
        mc_wall = time.perf_counter() - t2
    finally:
        client.close()
        if cluster is not None:
            cluster.close()

    context = {
        "command": "python -m study" + (" --quick" if a.quick else "") + (f" --draws {a.draws}" if a.draws else ""),
        "cycle": duty_cycle.get(cycle),
        "paper_cycle": duty_cycle.get(PAPER),
        "wall": time.perf_counter() - t0,
        "sweep_wall": sweep_wall,
        "mc_wall": mc_wall,
        "n_runs": len(results) + 2 + len(paper[1]) + len(cases) + len(mcc)
        + sum(len(ch) for _, ch in losses.alternatives(sweep.fmu_variables())),
        "n_paper": 2 + len(paper[1]),
        "n_alternatives": sum(len(ch) for _, ch in losses.alternatives(sweep.fmu_variables())),
        "workers": (f"{workers} workers at {a.scheduler}" if a.scheduler else f"a LocalCluster of {workers} worker "
                    "processes"),
        "fmus": {p.name: _fmu_id(p) for p in (runner.fmu_path(k) for k in runner.FMUS)},
    }
    path, mc = write_outputs(a.out, results, paper, metrics, mcc, mc_metrics, context, alternatives)
    failed = sum(1 for m in metrics if "error" in m) + len(mc["failed"])
    print(f"wrote {path} ({time.perf_counter() - t0:.1f} s" + (f", {failed} runs failed" if failed else "") + ")")
    return 1 if failed else 0


def _fmu_id(path):
    from fmpy import read_model_description

    md = read_model_description(str(path))
    return f"GUID {md.guid}"
