"""The study's report: Markdown tables, PNG figures, and the paper's
questions 1-4 answered in text that is written from the computed numbers
(so it changes when they do): the headline energy differences with the
Monte Carlo's 90 % intervals, and for each effect the model still leaves
out, which way it would push them, with the numbers of these runs that say
how far.

Requirements for Q1 and Q3: the paper states none, so the ones judged here
are stated in `REQUIREMENTS` and printed with the answers.
"""

import math

import numpy as np

from . import analysis, controllers, losses

BAR = 1e-5
KJ = 1e-3
STEP_SPEED = controllers.PUMP_DISPLACEMENTS[0] * controllers.W_50HZ / controllers.Q_S  # rad/s per smallest pump

REQUIREMENTS = {
    # steady speed within 1 % of the top speed (100 rad/s) RMS over the holds
    "hold_rms": 1.0,
    # the creep within 25 % of its 8 rad/s RMS
    "creep_rms": 2.0,
    # peak pressure at most 25 % over the 190 bar relief setting (a gear pump's
    # and a hose's margin over the working pressure)
    "peak_pressure": 1.25 * 190e5,
}
# A solenoid on/off valve's rated life, for how long the switching lets it
# live (an order of magnitude: cartridge poppet valves are rated 1e7 or so).
VALVE_LIFE = 1e7
# Assumed for the estimates of what the model leaves out (stated in the report):
# the rotor of an 11 kW 4-pole motor and the four gear pumps on its shaft, kg.m2
SHAFT_INERTIA = 0.06

# Energy terms, for the stacked plot and the tables: (key, label)
HYDRAULIC_LOSSES = (("E_relief", "relief valve"), ("E_valve", "distribution valve"), ("E_leakage", "leakage"),
                    ("E_friction", "motor viscous"), ("E_motor_friction", "motor Coulomb"))
SHAFT_LOSSES = (("E_bypass", "bypass (e)"), ("E_pump_friction", "pump friction"), ("E_idle", "idling pumps"),
                ("E_motor_loss", "electric motor"), ("E_inverter_loss", "inverter"))
YMAX_BAR = 260  # pressure plots: the working range, so one start-up spike does not flatten the rest
COLORS = {"a": "tab:blue", "b": "tab:green", "c": "tab:orange", "d": "tab:red", "e": "tab:purple", "p": "k"}
NAMES = {"a": "(a)", "b": "(b)", "c": "(c)", "d": "(d)", "e": "(e)"}


def _pct(x):
    return f"{100 * x:.1f} %"


def _kj(x, digits=1):
    return f"{x * KJ:.{digits}f}"


# --- figures ---------------------------------------------------------------

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _one_row_per_strategy(results, path, draw, ylabel, xlabel):
    """A figure with one panel per strategy on shared axes; `draw(ax, s, r)`
    fills a panel and returns its title."""
    plt = _plt()
    fig, axes = plt.subplots(len(results), 1, figsize=(11, 2.1 * len(results)), sharex=True, sharey=True)
    for ax, (s, r) in zip(np.atleast_1d(axes), results.items()):
        ax.set_title(draw(ax, s, r), fontsize=9, loc="left")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel(xlabel)
    _save(plt, fig, path)


def plot_speed(results, path):
    def draw(ax, s, r):
        t = r.series["time"]
        ax.plot(t, r.series["speed_demand"], "k--", lw=1, label="demand")
        ax.plot(t, r.series["motor_speed"], color=COLORS[s], lw=0.8, label="motor speed")
        return f"{r.metrics['label']}: {r.metrics['speed_rms']:.2f} rad/s RMS error"

    _one_row_per_strategy(results, path, draw, "rad/s", "time [s]")


def plot_pressures(results, path):
    def draw(ax, s, r):
        t = r.series["time"]
        ax.plot(t, r.series["pump_pressure_peak"] * BAR, color=COLORS[s], lw=0.6, alpha=0.5,
                label="p_p, peak over each step")
        ax.plot(t, r.series["pump_pressure"] * BAR, color=COLORS[s], lw=1.2, label="pump line p_p")
        ax.plot(t, r.series["motor_pressure"] * BAR, color="k", lw=0.5, alpha=0.8, label="motor line p_s")
        ax.axhline(190, color="gray", ls=":", lw=1, label="relief setting")
        ax.set_ylim(-5, YMAX_BAR)
        peak = r.metrics["peak_pump_pressure"] * BAR
        note = f" (off scale at t = {r.metrics['peak_pump_pressure_time']:.2f} s)" if peak > YMAX_BAR else ""
        return f"{r.metrics['label']}: peak p_p {peak:.0f} bar{note}"

    _one_row_per_strategy(results, path, draw, "bar", "time [s] (samples every 10 ms; the faint line is the FMU's "
                                                      "peak output over each step)")


def plot_losses(results, path):
    plt = _plt()
    fig, axes = plt.subplots(1, len(results), figsize=(3.0 * len(results), 4.4), sharey=False)
    kinds = [("E_load", "work on the load")] + list(HYDRAULIC_LOSSES) + list(SHAFT_LOSSES)
    colors = ["tab:green", "tab:orange", "#ffbb78", "tab:blue", "#aec7e8", "tab:red", "#ff9896", "tab:purple",
              "#c5b0d5", "tab:brown", "#c49c94"][:len(kinds)]
    for ax, (s, r) in zip(np.atleast_1d(axes), results.items()):
        t = r.series["time"]
        ax.stackplot(t, *[r.series[k] * KJ for k, _ in kinds], labels=[lab for _, lab in kinds], colors=colors)
        ax.plot(t, r.series["E_electric"] * KJ, "k", lw=1, label="E_electric (from the wire)")
        ax.set_title(r.metrics["label"], fontsize=8)
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("cumulative energy [kJ]")
    np.atleast_1d(axes)[0].legend(loc="upper left", fontsize=6)
    _save(plt, fig, path)


def plot_paper(open_loop, strategies, path):
    """The paper's 20 dm3/min case: its open-loop run with and without the
    losses (the paper's figure 8 is the run without), and every strategy
    asked for the same operating point."""
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    for (key, r), ls in zip(open_loop.items(), ("--", "-")):
        s = r.series
        axes[0, 0].plot(s["time"], s["pump_pressure_peak"] * BAR, "k", ls=ls, lw=1, label=f"p_p, {key}")
        axes[0, 0].plot(s["time"], s["motor_pressure_peak"] * BAR, "tab:gray", ls=ls, lw=1, label=f"p_s, {key}")
        axes[1, 0].plot(s["time"], s["motor_speed"], "k", ls=ls, lw=1, label=key)
        axes[1, 0].plot(s["time"], s["relief_flow"] * 6e4, "tab:red", ls=ls, lw=0.8, label=f"relief flow [l/min], {key}")
    axes[0, 0].set_title("the paper's run: pumps 1-3 at 20 dm3/min, open loop (peak outputs)", fontsize=9)
    axes[0, 0].set_ylabel("bar")
    axes[1, 0].set_ylabel("rad/s; l/min")
    for st, r in strategies.items():
        s = r.series
        axes[0, 1].plot(s["time"], s["pump_pressure_peak"] * BAR, color=COLORS[st], lw=0.9, label=r.metrics["label"])
        axes[1, 1].plot(s["time"], s["motor_speed"], color=COLORS[st], lw=0.9, label=r.metrics["label"])
    r0 = next(iter(strategies.values()))
    axes[1, 1].plot(r0.series["time"], r0.series["speed_demand"], "k--", lw=0.8, label="demand")
    axes[0, 1].set_title("the strategies asked for the same operating point (p_p, peak output)", fontsize=9)
    axes[0, 1].set_ylim(-5, YMAX_BAR)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    _save(plt, fig, path)


def plot_monte_carlo(metrics, nominal, path, tag="mc"):
    draws = analysis.by_draw(metrics, tag)
    if not draws:
        return False
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for (x, y), color in zip(analysis.HEADLINE, ("tab:blue", "tab:green")):
        for ax, (q, lab) in zip(axes[:2], analysis.QUANTITIES):
            _, d = analysis.paired(draws, x, y, q)
            if not len(d):
                continue
            lo, hi = analysis.interval(d)
            ax.hist(d * KJ, bins=25, color=color, alpha=0.45, label=f"({x}) - ({y}), {len(d)} draws")
            for v in (lo, hi):
                ax.axvline(v * KJ, color=color, ls=":", lw=1)
            if x in nominal and y in nominal:
                ax.axvline((nominal[x][q] - nominal[y][q]) * KJ, color=color, lw=2)
            ax.set_xlabel(f"difference in {lab} [kJ]")
            ax.set_title("dotted: 90 % interval; solid: nominal run", fontsize=8)
    axes[0].axvline(0, color="k", lw=0.6)
    axes[1].axvline(0, color="k", lw=0.6)
    strategies = sorted({s for d in draws.values() for s in d})
    data = [analysis.values(draws, s, "wire_efficiency")[1] * 100 for s in strategies]
    axes[2].boxplot(data, whis=(5, 95), showfliers=False)
    axes[2].set_xticks(range(1, len(strategies) + 1), [NAMES.get(s, s) for s in strategies])
    axes[2].set_ylabel("wire-to-load efficiency [%]")
    axes[2].set_title("boxes: quartiles; whiskers: 5-95 %", fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    _save(plt, fig, path)
    return True


def plot_sensitivity(sens, path, top=10):
    if not any(sens.values()):
        return False
    plt = _plt()
    fig, axes = plt.subplots(1, len(sens), figsize=(6 * len(sens), 4.2), sharex=True)
    for ax, ((x, y), rows) in zip(np.atleast_1d(axes), sens.items()):
        rows = [r for r in rows if r[0] not in losses.GEAR_FRICTION][:top][::-1]
        ax.barh([r[0] for r in rows], [r[1] for r in rows], color=["tab:red" if r[1] > 0 else "tab:blue" for r in rows])
        ax.set_title(f"E_electric ({x}) - ({y}): rank correlation with each coefficient", fontsize=8)
        ax.axvline(0, color="k", lw=0.6)
        ax.set_xlim(-1, 1)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    _save(plt, fig, path)
    return True


EFFICIENCY = "wire_efficiency"  # what the sweep's figures and tables show


def plot_sweep(sweep, path):
    plt = _plt()
    ok = [m for m in sweep if "error" not in m and m.get("tag") == "load-speed"]
    speeds = sorted({m["speed_scale"] for m in ok})
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for s in sorted({m["strategy"] for m in ok}):
        label = next(m["label"] for m in ok if m["strategy"] == s)
        for v in speeds:
            pts = sorted((m["load_level"], m[EFFICIENCY], m["speed_rms"]) for m in ok
                         if m["strategy"] == s and m["speed_scale"] == v)
            if not pts:
                continue
            L, eff, err = map(np.array, zip(*pts))
            top = v == max(speeds)
            kw = dict(color=COLORS.get(s), lw=2 if top else 0.8, alpha=1 if top else 0.35,
                      label=label if top else None, marker="o" if top else None, ms=3)
            axes[0].plot(L, 100 * eff, **kw)
            axes[1].plot(L, err, **kw)
    axes[0].set_ylabel("wire-to-load efficiency (E_load / E_electric) [%]")
    axes[1].set_ylabel("speed error, RMS over the cycle [rad/s]")
    for ax in axes:
        ax.set_xlabel("load torque (constant over the cycle) [N.m]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"sweep: bold = cycle speeds x{max(speeds):g}; faint = x" + ", x".join(f"{v:g}" for v in speeds[:-1]),
                 fontsize=9)
    _save(plt, fig, path)


def plot_dynamics(sweep, path):
    plt = _plt()
    ok = [m for m in sweep if "error" not in m and m.get("tag") == "dynamics"]
    if not ok:
        return False
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    relief = sorted({m["relief_time_constant"] for m in ok})
    for s in sorted({m["strategy"] for m in ok}):
        label = next(m["label"] for m in ok if m["strategy"] == s)
        pts = sorted((m["actuator_time_constant"], m["speed_rms_hold"]) for m in ok
                     if m["strategy"] == s and m["relief_time_constant"] == max(relief))
        x, y = map(np.array, zip(*pts))
        axes[0].plot(1e3 * x, y, "o-", color=COLORS.get(s), label=label)
        for ta in sorted({m["actuator_time_constant"] for m in ok if m["strategy"] == s}):
            pts = sorted((m["relief_time_constant"], m["peak_pump_pressure"]) for m in ok
                         if m["strategy"] == s and m["actuator_time_constant"] == ta)
            x, y = map(np.array, zip(*pts))
            axes[1].plot(1e3 * x, y * BAR, "o-" if ta == 0.02 else ":", color=COLORS.get(s),
                         label=label if ta == 0.02 else None, alpha=1 if ta == 0.02 else 0.4)
    axes[0].set_xlabel("on/off valve or swash-plate time constant [ms]")
    axes[0].set_ylabel("speed error on holds, RMS [rad/s]")
    axes[0].set_title(f"relief valve T_z = {1e3 * max(relief):g} ms", fontsize=9)
    axes[1].set_xlabel("relief valve time constant T_z [ms]")
    axes[1].set_ylabel("peak pump-line pressure (peak output) [bar]")
    axes[1].set_title("solid: actuator 20 ms; dotted: the other actuator times", fontsize=9)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    _save(plt, fig, path)
    return True


# --- tables ------------------------------------------------------------------

def energy_table(M):
    rows = ["| strategy | E_load [kJ] | relief [kJ] | valve [kJ] | leakage [kJ] | motor friction [kJ] "
            "| make-up [kJ] | ΔE_stored [kJ] | E_pump [kJ] | bypass [kJ] | E_hydraulic [kJ] | efficiency "
            "| balance defect |",
            "|---|" + "---:|" * 12]
    for s, m in M.items():
        rows.append(f"| {m['label']} | {_kj(m['E_load'])} | {_kj(m['E_relief'], 2)} | {_kj(m['E_valve'], 2)} "
                    f"| {_kj(m['E_leakage'])} | {_kj(m['E_friction'] + m['E_motor_friction'], 2)} "
                    f"| {m['E_makeup'] * KJ:.1e} | {m['dE_stored'] * KJ:.4f} | {_kj(m['E_pump'])} "
                    f"| {_kj(m['E_bypass'])} | {_kj(m['E_hydraulic'])} | {_pct(m['efficiency'])} "
                    f"| {m['balance_defect']:.1e} |")
    return "\n".join(rows)


def wire_table(M):
    rows = ["| strategy | E_hydraulic [kJ] | pump friction [kJ] | idling pumps [kJ] | E_pump_shaft [kJ] "
            "| electric motor [kJ] | inverter [kJ] | E_electric [kJ] | mean electric power [kW] "
            "| wire to load | wire defect |",
            "|---|" + "---:|" * 10]
    for s, m in M.items():
        rows.append(f"| {m['label']} | {_kj(m['E_hydraulic'])} | {_kj(m['E_pump_friction'])} | {_kj(m['E_idle'])} "
                    f"| {_kj(m['E_pump_shaft'])} | {_kj(m['E_motor_loss'])} | {_kj(m['E_inverter_loss'])} "
                    f"| {_kj(m['E_electric'])} | {m['mean_electric_power'] / 1e3:.2f} | {_pct(m['wire_efficiency'])} "
                    f"| {m['wire_defect']:.1e} |")
    return "\n".join(rows)


def _f(x, fmt):
    """`x` formatted, or a dash where the cycle has no such segment (NaN)."""
    return "–" if isinstance(x, float) and math.isnan(x) else format(x, fmt)


def dynamics_table(M):
    rows = ["| strategy | speed error RMS [rad/s] | max abs [rad/s] | IAE [rad] | RMS on holds | RMS creep "
            "| RMS accelerating | max on load changes | peak p_p [bar] | sampled max p_p [bar] | peak p_s [bar] "
            "| on/off valve toggles | continuous-command reversals |",
            "|---|" + "---:|" * 12]
    for s, m in M.items():
        rev = f"{m['command_reversals']} ({m['command_name']})" if m["command_name"] else "–"
        rows.append(f"| {m['label']} | {m['speed_rms']:.2f} | {m['speed_max_abs']:.1f} | {m['speed_iae']:.1f} "
                    f"| {_f(m['speed_rms_hold'], '.2f')} | {_f(m['speed_rms_creep'], '.2f')} "
                    f"| {_f(m['speed_rms_accelerate'], '.2f')} "
                    f"| {_f(m['speed_max_load_change'], '.1f')} | {m['peak_pump_pressure'] * BAR:.0f} "
                    f"| {m['sampled_peak_pump_pressure'] * BAR:.0f} "
                    f"| {m['peak_motor_pressure'] * BAR:.0f} | {m['valve_toggles']} | {rev} |")
    return "\n".join(rows)


def sweep_table(sweep):
    ok = [m for m in sweep if "error" not in m and m.get("tag") == "load-speed"]
    if not ok:
        return "(no load-speed sweep runs)"
    strategies = sorted({m["strategy"] for m in ok})
    keys = sorted({(m["load_level"], m["speed_scale"]) for m in ok})
    by = {(m["strategy"], m["load_level"], m["speed_scale"]): m for m in ok}
    rows = ["| load [N.m] | speed scale | " + " | ".join(f"{NAMES.get(s, s)} wire to load / RMS error [rad/s]"
                                                      for s in strategies) + " |",
            "|---:|---:|" + "---:|" * len(strategies)]
    for L, v in keys:
        cells = []
        for s in strategies:
            m = by.get((s, L, v))
            cells.append(f"{_pct(m[EFFICIENCY])} / {m['speed_rms']:.2f}" if m else "–")
        rows.append(f"| {L:g} | {v:g} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def dynamics_sweep_table(sweep):
    ok = [m for m in sweep if "error" not in m and m.get("tag") == "dynamics"]
    if not ok:
        return "(no dynamics sweep runs)"
    rows = ["| strategy | actuator time constant [ms] | relief T_z [ms] | RMS on holds [rad/s] "
            "| max on load changes [rad/s] | peak p_p [bar] | sampled max p_p [bar] | E_relief [kJ] "
            "| wire to load | valve toggles |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for m in sorted(ok, key=lambda m: (m["strategy"], m["actuator_time_constant"], m["relief_time_constant"])):
        rows.append(f"| {m['label']} | {1e3 * m['actuator_time_constant']:g} | {1e3 * m['relief_time_constant']:g} "
                    f"| {m['speed_rms_hold']:.2f} | {m['speed_max_load_change']:.1f} "
                    f"| {m['peak_pump_pressure'] * BAR:.0f} | {m['sampled_peak_pump_pressure'] * BAR:.0f} "
                    f"| {m['E_relief'] * KJ:.2f} | {_pct(m[EFFICIENCY])} | {m['valve_toggles']} |")
    return "\n".join(rows)


# --- answers -----------------------------------------------------------------

def _verdicts(m):
    R = REQUIREMENTS
    return {
        "hold": m["speed_rms_hold"] <= R["hold_rms"],
        "creep": m["speed_rms_creep"] <= R["creep_rms"],
        "peak": m["peak_pump_pressure"] <= R["peak_pressure"],
    }


def _failed(m):
    v = _verdicts(m)
    R = REQUIREMENTS
    out = []
    if not v["hold"]:
        out.append(f"the speed on holds ({m['speed_rms_hold']:.3f} rad/s RMS > {R['hold_rms']:g})")
    if not v["creep"]:
        out.append(f"the creep ({m['speed_rms_creep']:.3f} rad/s RMS > {R['creep_rms']:g})")
    if not v["peak"]:
        out.append(f"the peak pressure ({m['peak_pump_pressure'] * BAR:.0f} bar > "
                   f"{R['peak_pressure'] * BAR:.0f} bar, in the step ending at t = {m['peak_pump_pressure_time']:.2f} s, "
                   f"{m['peak_pump_pressure_kind']})")
    return out


def _span(values, fmt):
    """'lo to hi', or one value when both read the same."""
    lo, hi = fmt.format(min(values)), fmt.format(max(values))
    return lo if lo == hi else f"{lo} to {hi}"


def _join(items):
    items = list(items)
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def _sweep_by(sweep, tag="load-speed"):
    return [m for m in sweep if "error" not in m and m.get("tag") == tag]


def answer_q1(M):
    R = REQUIREMENTS
    lines = [
        "Requirements assumed here (the paper states none): on holds the speed within "
        f"{R['hold_rms']:g} rad/s RMS of the demand (1 % of the 100 rad/s top speed), the 8 rad/s creep within "
        f"{R['creep_rms']:g} rad/s RMS, and the pump line never above {R['peak_pressure'] * BAR:.0f} bar "
        "(25 % over the relief setting).",
        "",
    ]
    for s, m in M.items():
        failed = _failed(m)
        verdict = "meets all three" if not failed else "fails on " + _join(failed)
        lines.append(f"- {m['label']} {verdict}: {m['speed_rms_hold']:.2f} rad/s RMS on holds, "
                     f"{m['speed_rms_creep']:.2f} on the creep, peak {m['peak_pump_pressure'] * BAR:.0f} bar.")
    lines.append("")
    digital_ok = [s for s in ("a", "b") if s in M and not _failed(M[s])]
    trad_ok = [s for s in ("c", "d", "e") if s in M and not _failed(M[s])]
    if "a" in M:
        lines.append(
            f"At constant shaft speed the digital pump can only deliver flow in steps of its smallest pump, "
            f"2 cm3/rev, worth {STEP_SPEED:.1f} rad/s of motor speed at 50 Hz; with the paper's small motor inertia "
            f"(5.4e-3 kg.m2) the flow is not averaged, so a demand between two steps makes the speed loop dither "
            f"between neighbouring codes ({M['a']['valve_toggles']} valve toggles over the {M['a']['duration']:g} s "
            f"cycle) and the speed swings with it ({M['a']['speed_rms_hold']:.2f} rad/s RMS on holds, "
            f"{M['a']['speed_rms_creep']:.2f} on the creep, i.e. {100 * M['a']['speed_rms_creep'] / 8:.0f} % "
            f"of the creep speed).")
    if "b" in M:
        lines.append(
            f"With the inverter the steps are filled in by the shaft speed, and the digital pump holds "
            f"{M['b']['speed_rms_hold']:.2f} rad/s RMS on holds and {M['b']['speed_rms_creep']:.2f} on the creep"
            + (f", against {M['c']['speed_rms_hold']:.2f} and {M['c']['speed_rms_creep']:.2f} for the "
               f"variable-displacement pump" if "c" in M else "") + ".")
    verdict = []
    if digital_ok:
        verdict.append("yes, for " + _join(M[s]["label"] for s in digital_ok))
    bad = [s for s in ("a", "b") if s in M and s not in digital_ok]
    if bad:
        verdict.append("no, for " + _join(M[s]["label"] for s in bad))
    if verdict:
        lines.append("")
        lines.append("**Answer:** " + "; ".join(verdict) + "." +
                     (f" (The traditional supplies meeting them: {_join(M[s]['label'] for s in trad_ok)}.)"
                      if trad_ok else " (None of the traditional supplies meets them either.)"))
    return "\n".join(lines)


def _trend(pts):
    """+1 if the values rise along the sorted points, -1 if they fall, 0 otherwise."""
    y = [p[1] for p in sorted(pts)]
    if len(y) < 2:
        return 0
    d = np.diff(y)
    return 1 if np.all(d > 0) else -1 if np.all(d < 0) else 0


def _sweep_trends(ok):
    """Sentences on how efficiency goes with load and with speed, per strategy."""
    words = {1: "rises", -1: "falls", 0: "is not monotonic"}
    v_top = max(m["speed_scale"] for m in ok)
    L_mid = sorted({m["load_level"] for m in ok})[len({m["load_level"] for m in ok}) // 2]
    out = []
    groups = {}
    for s in sorted({m["strategy"] for m in ok}):
        vs_load = [(m["load_level"], m[EFFICIENCY]) for m in ok if m["strategy"] == s and m["speed_scale"] == v_top]
        vs_speed = [(m["speed_scale"], m[EFFICIENCY]) for m in ok if m["strategy"] == s and m["load_level"] == L_mid]
        key = (_trend(vs_load), _trend(vs_speed))
        groups.setdefault(key, []).append((s, sorted(vs_load)))
    for (tl, ts), members in groups.items():
        names = _join(f"({s})" for s, _ in members)
        ranges = "; ".join(f"({s}) {_pct(p[0][1])} at {p[0][0]:g} N.m → {_pct(p[-1][1])} at {p[-1][0]:g} N.m"
                           for s, p in members if p)
        why = ""
        if tl < 0:
            why = (" (the leakage power grows with the square of the pressure, the useful power M w only "
                   "linearly with it)")
        elif tl > 0:
            why = (" (the losses that do not grow with the load, such as the electric motor's no-load loss, the "
                   "pumps' viscous and constant friction and, for (d) and (e), the flow sent to tank, weigh less "
                   "as the useful power grows)")
        else:
            def peak(s, p):
                at = max(p, key=lambda x: x[1])[0]
                # The load of the best efficiency at each speed scale: say
                # where it is not the top speed's.
                best = {}
                for m in ok:
                    if m["strategy"] == s and m["speed_scale"] != v_top:
                        b = best.get(m["speed_scale"])
                        if b is None or m[EFFICIENCY] > b[1]:
                            best[m["speed_scale"]] = (m["load_level"], m[EFFICIENCY])
                other = sorted({L for L, _ in best.values() if L != at})
                return f"({s}) at {at:g} N.m" + (
                    f", at {_join(f'{L:g}' for L in other)} N.m at some lower speeds" if other else "")

            peaks = "; ".join(peak(s, p) for s, p in members if p)
            why = (f", peaking (at speeds x{v_top:g} unless said: {peaks}): the losses that do not grow with the "
                   "load weigh most at light loads, the leakage at heavy ones")
        out.append(f"- For {names} the wire-to-load efficiency {words[tl]} with load{why} ({ranges}, speeds x{v_top:g}) and "
                   f"{words[ts]} with speed (at {L_mid:g} N.m).")
    return out


def answer_q3(M, sweep):
    lines = []
    for s, m in M.items():
        sw = ""
        if m["valve_toggles"]:
            rate = m["valve_toggles"] / m["duration"] * 3600
            each = m["valve_toggles_each"]
            busiest = int(np.argmax(each))
            worst = each[busiest] / m["duration"] * 3600
            sw = (f"; {m['valve_toggles']} on/off valve toggles in {m['duration']:g} s, {rate:.0f} an hour "
                  f"({', '.join(str(n) for n in each)} for pumps 1 to 4), so pump {busiest + 1}'s valve, rated "
                  f"{VALVE_LIFE:.0e} switchings (each toggle counted as one), lasts about "
                  f"{VALVE_LIFE / worst:.0f} hours of this cycle")
        start = ""
        if m["peak_pump_pressure_kind"] == "stop" and m["peak_pump_pressure_time"] < 1.0:
            start = (" (the start: flow against the closed distribution valve before the lagging relief valve "
                     "has opened)")
        lines.append(
            f"- {m['label']}: {m['speed_rms_accelerate']:.2f} rad/s RMS while accelerating, "
            f"{m['speed_rms_decelerate']:.2f} while decelerating, worst {m['speed_max_load_change']:.0f} rad/s on a "
            f"load change; peak pump line {m['peak_pump_pressure'] * BAR:.0f} bar in the step ending at t = "
            f"{m['peak_pump_pressure_time']:.2f} s ({m['peak_pump_pressure_kind']}){start}, peak motor line "
            f"{m['peak_motor_pressure'] * BAR:.0f} bar; relief valve energy {m['E_relief'] * KJ:.2f} kJ" + sw + ".")
    if M:
        worst = {s: m["speed_max_load_change"] for s, m in M.items()}
        lo, hi = min(worst.values()), max(worst.values())
        lines.append("")
        if hi <= 1.3 * lo:
            lines.append(
                f"The worst speed deviations ({lo:.0f}–{hi:.0f} rad/s, at load steps) are nearly the same for every "
                "supply: a load step on the paper's light motor (5.4e-3 kg.m2) is taken by the oil compressed in the "
                "motor line within a few milliseconds, faster than any supply or controller can act, so they "
                "measure the drive, not the supply.")
        else:
            lines.append(f"The worst speed deviations on load changes range from {lo:.0f} rad/s "
                         f"({_join(M[s]['label'] for s in worst if worst[s] == lo)}) to {hi:.0f} rad/s "
                         f"({_join(M[s]['label'] for s in worst if worst[s] == hi)}).")
    dyn = _sweep_by(sweep, "dynamics")
    if dyn:
        lines.append("")
        for s in sorted({m["strategy"] for m in dyn}):
            pts = [m for m in dyn if m["strategy"] == s]
            lab = pts[0]["label"]
            ta = sorted({m["actuator_time_constant"] for m in pts})
            tr = sorted({m["relief_time_constant"] for m in pts})
            hold = {m["actuator_time_constant"]: m["speed_rms_hold"] for m in pts
                    if m["relief_time_constant"] == max(tr)}
            peak = {m["relief_time_constant"]: m["peak_pump_pressure"] for m in pts
                    if m["actuator_time_constant"] == (0.02 if 0.02 in ta else ta[0])}
            txt = f"- {lab}: "
            if len(ta) > 1:
                txt += (f"actuator time constant {1e3 * ta[0]:g} → {1e3 * ta[-1]:g} ms changes the hold error "
                        f"{hold[ta[0]]:.2f} → {hold[ta[-1]]:.2f} rad/s RMS; ")
            txt += (f"relief valve T_z {1e3 * tr[0]:g} → {1e3 * tr[-1]:g} ms changes the peak pump pressure "
                    f"{peak[tr[0]] * BAR:.0f} → {peak[tr[-1]] * BAR:.0f} bar.")
            if len(tr) > 2:
                curves = {a: [m["peak_pump_pressure"] for m in sorted(pts, key=lambda m: m["relief_time_constant"])
                              if m["actuator_time_constant"] == a] for a in ta}
                rising = [a for a, c in curves.items() if np.all(np.diff(c) > 0)]
                other = [a for a in curves if a not in rising]
                txt += ((" The peak rises with T_z." if len(curves) == 1 else
                         " The peak rises with T_z at every actuator time constant.") if not other else
                        f" The peak rises with T_z at actuator time constant {_join(f'{1e3 * a:g}' for a in rising) or 'none'}"
                        f" ms and not at {_join(f'{1e3 * a:g}' for a in other)} ms: these are the peak outputs, the "
                        "maximum of the continuous solution, so that is no aliasing but the runs' own difference "
                        "(the switching sequence changes with T_z).")
            lines.append(txt)
    if all(s in M for s in ("b", "c")):
        b, c = M["b"], M["c"]
        ratio = b["speed_rms_accelerate"] / max(c["speed_rms_accelerate"], 1e-12)
        lines.append("")
        lines.append(
            f"**Answer:** with the inverter, the digital pump's dynamics are "
            + ("of the same order as the variable pump's" if ratio <= 2 else "clearly slower than the variable pump's")
            + f" ({ratio:.1f} times its RMS error while accelerating, where each code change needs a speed "
            f"ramp), and its peak pressures are {'within' if b['peak_pump_pressure'] <= 1.1 * c['peak_pump_pressure'] else 'above'} "
            f"10 % of it ({b['peak_pump_pressure'] * BAR:.0f} against {c['peak_pump_pressure'] * BAR:.0f} bar)"
            + (f"; at constant speed it is not, its speed dithering by about a pump step ({STEP_SPEED:.0f} rad/s) "
               f"at {M['a']['valve_toggles'] / M['a']['duration']:.0f} valve toggles a second"
               if "a" in M and not _verdicts(M["a"])["hold"] else "") + ".")
    return "\n".join(lines)


def answer_q2(M, sweep, mc):
    lines = []
    S = mc.get("cycle_strategies", {}) if mc else {}

    def band(s, q="wire_efficiency"):
        v = S.get((s, q))
        return f" (90 % interval {_pct(v['lo'])} to {_pct(v['hi'])})" if v else ""

    lines.append("Over the cycle, from the wire to the load (E_load / E_electric, the electric motor and, for (b), "
                 "the inverter included): " + "; ".join(f"{m['label']} {_pct(m['wire_efficiency'])}{band(s)}"
                                                        for s, m in M.items()) + ".")
    lines.append("")
    lines.append("From the pumps' hydraulic output into the pump line to the load (E_load / E_hydraulic; for (e) "
                 "E_hydraulic includes the bypassed flow's power, for (a) and (b) it leaves out the idling pumps' "
                 "flow through their unloading valves): " + "; ".join(f"{NAMES.get(s, s)} {_pct(m['efficiency'])}"
                                                            for s, m in M.items()) + ".")
    digital = [s for s in ("a", "b") if s in M]
    best = max(digital, key=lambda s: M[s]["wire_efficiency"]) if digital else None
    for base in ("e", "d"):
        if base in M and best:
            b = M[base]
            lines.append("")
            lines.append(
                f"Replacing {b['label']} by the digital pump ({best}) changes the wire-to-load efficiency from "
                f"{_pct(b['wire_efficiency'])} to {_pct(M[best]['wire_efficiency'])}, "
                f"{M[best]['wire_efficiency'] / max(b['wire_efficiency'], 1e-12):.1f} times"
                + (f"; (e) sends {_pct(b['E_bypass'] / b['E_electric'])} of what it draws from the wire to tank "
                   f"through its bypass and loses {_pct(b['E_pump_friction'] / b['E_electric'])} in the friction of "
                   f"four pumps always at full flow" if base == "e" else
                   f"; (d) loses {_pct(b['E_relief'] / b['E_electric'])} of what it draws over the relief valve and "
                   f"{_pct(b['E_valve'] / b['E_electric'])} in the distribution valve") + ".")
    if "c" in M:
        c = M["c"]
        for s in digital:
            gap = M[s]["wire_efficiency"] - c["wire_efficiency"]
            lines.append("")
            lines.append(
                f"Against the variable-displacement pump (c), {M[s]['label']} is {abs(100 * gap):.1f} points "
                f"{'higher' if gap > 0 else 'lower'} from the wire ({_pct(M[s]['wire_efficiency'])} against "
                f"{_pct(c['wire_efficiency'])}); see the decomposition under question 4 for which losses make "
                "the difference.")
    ok = _sweep_by(sweep)
    if ok:
        lines.append("")
        lines.append(f"Across the sweep ({len(ok)} runs: constant loads "
                     f"{min(m['load_level'] for m in ok):g}–{max(m['load_level'] for m in ok):g} N.m, the cycle's "
                     f"speeds scaled by {min(m['speed_scale'] for m in ok):g}–{max(m['speed_scale'] for m in ok):g}), "
                     "wire to load:")
        for s in sorted({m["strategy"] for m in ok}):
            e = [m[EFFICIENCY] for m in ok if m["strategy"] == s]
            lab = next(m["label"] for m in ok if m["strategy"] == s)
            lines.append(f"- {lab}: {_pct(min(e))} to {_pct(max(e))}")
        by = {(m["strategy"], m["load_level"], m["speed_scale"]): m[EFFICIENCY] for m in ok}
        for s in ("a", "b"):
            diffs = [by[(s, L, v)] - by[("c", L, v)] for (x, L, v) in by if x == s and ("c", L, v) in by]
            if diffs:
                lines.append(f"- ({s}) minus (c) at the same operating point: {100 * min(diffs):+.1f} to "
                             f"{100 * max(diffs):+.1f} points")
        lines.append("")
        lines += _sweep_trends(ok)
    if "c" in M and digital:
        gaps = [100 * (M[s]["wire_efficiency"] - M["c"]["wire_efficiency"]) for s in digital]
        lines.append("")
        lines.append(
            "**Answer:** with the loss models on, on this cycle the digital pump turns "
            + _join(f"{_pct(M[s]['wire_efficiency'])} ({s})" for s in digital)
            + " of the electric energy it draws into work, "
            + _span(gaps, "{:+.1f}")
            + f" points against the variable-displacement pump ({_pct(M['c']['wire_efficiency'])})"
            + (f", and {min(M[s]['wire_efficiency'] for s in digital) / max(M['e']['wire_efficiency'], 1e-12):.1f} "
               f"times the efficiency of a fixed pump with an open-centre bypass ({_pct(M['e']['wire_efficiency'])})"
               if "e" in M else "")
            + ".")
    return "\n".join(lines)


DECOMPOSE = (("E_leakage", "leakage"), ("E_valve", "distribution valve"), ("E_relief", "relief valve"),
             ("E_friction", "motor viscous"), ("E_motor_friction", "motor Coulomb"), ("E_bypass", "bypass"),
             ("E_pump_friction", "pump friction"), ("E_idle", "idling pumps"), ("E_motor_loss", "electric motor"),
             ("E_inverter_loss", "inverter"), ("E_load", "work on the load"), ("dE_stored", "stored energy"),
             ("E_makeup", "make-up (negative: supplied)"))


def decomposition_table(M, pairs):
    """Where a difference in E_electric comes from: each term's difference
    in the nominal runs (they add up to the difference of E_electric)."""
    pairs = [(x, y) for x, y in pairs if x in M and y in M]
    rows = ["| term | " + " | ".join(f"({x}) − ({y}) [kJ]" for x, y in pairs) + " |",
            "|---|" + "---:|" * len(pairs)]
    for k, lab in DECOMPOSE:
        sign = -1 if k == "E_makeup" else 1
        rows.append(f"| {lab} | " + " | ".join(f"{sign * (M[x][k] - M[y][k]) * KJ:+.2f}" for x, y in pairs) + " |")
    rows.append("| **E_electric** | " + " | ".join(f"**{(M[x]['E_electric'] - M[y]['E_electric']) * KJ:+.2f}**"
                                                 for x, y in pairs) + " |")
    return "\n".join(rows)


def _largest_terms(M, x, y, n=3):
    terms = [(lab, (M[x][k] - M[y][k]) * (-1 if k == "E_makeup" else 1)) for k, lab in DECOMPOSE]
    terms.sort(key=lambda t: -abs(t[1]))
    return _join(f"{lab} {v * KJ:+.1f} kJ" for lab, v in terms[:n])


def _diff_verdict(s, x, y, what):
    """The verdict on x - y, and whether the draws are enough to give it:
    an end of the interval whose own Monte Carlo error (`lo_range`,
    `hi_range`) reaches across zero could turn it with other draws."""
    share = f" (({x}) exceeds ({y}) in {100 * s['above']:.1f} % of the draws)" if "above" in s else ""
    lo_r, hi_r = s.get("lo_range"), s.get("hi_range")
    if s["lo"] > 0:
        v = f"({x}) takes more {what} than ({y}) in at least 95 % of the draws"
        crossing = ("5th", lo_r) if lo_r and lo_r[0] <= 0 else None
    elif s["hi"] < 0:
        v = f"({x}) takes less {what} than ({y}) in at least 95 % of the draws"
        crossing = ("95th", hi_r) if hi_r and hi_r[1] >= 0 else None
    else:
        v = (f"the 90 % interval contains zero: within the loss coefficients' uncertainty the model cannot tell "
             f"({x}) from ({y}) on {what}")
        crossing = (("5th", lo_r) if lo_r and lo_r[1] > 0 else ("95th", hi_r) if hi_r and hi_r[0] < 0 else None)
    if crossing:
        end, r = crossing
        v += (f", narrowly: with {s['n']} draws the {end} percentile could lie anywhere from {r[0] * KJ:+.1f} to "
              f"{r[1] * KJ:+.1f} kJ, across zero, so other draws could turn this verdict")
    return v + share


def _diff_cells(s):
    r = s["relative"]
    nom = f"{s['nominal'] * KJ:+.1f}" if "nominal" in s else "–"
    nom_rel = f"{100 * r['nominal']:+.1f} %" if "nominal" in r else "–"
    return (f"{nom} | {s['median'] * KJ:+.1f} | {s['lo'] * KJ:+.1f} to {s['hi'] * KJ:+.1f} "
            f"| {nom_rel} | {100 * r['lo']:+.1f} to {100 * r['hi']:+.1f} % | {s['n']}")


def headline_table(diffs, pairs=analysis.HEADLINE):
    rows = ["| difference | nominal [kJ] | Monte Carlo median [kJ] | 90 % interval [kJ] | nominal, relative | "
            "90 % interval, relative | draws |", "|---|---:|---:|---:|---:|---:|---:|"]
    for x, y in pairs:
        for q, lab in analysis.QUANTITIES:
            s = diffs.get((x, y, q))
            if s:
                rows.append(f"| {q} ({x}) − ({y}): {lab} | " + _diff_cells(s) + " |")
    return "\n".join(rows)


def unloading_note(M):
    """What E_hydraulic leaves out for the digital pump: the flow its idling
    pumps circulate through their unloading valves, whose throttling is in
    E_idle (a pump-shaft loss), on the basis that would count it."""
    parts = [(s, M[s]["E_unloading"]) for s in ("a", "b") if s in M and "E_unloading" in M[s]]
    if not parts or "c" not in M:
        return ""
    c = M["c"]["E_hydraulic"]
    return (
        "E_hydraulic counts what enters the pump line ((e)'s bypass, which leaves from it, included). The flow the "
        "digital pump's idling pumps circulate to tank through their unloading valves never enters it: its "
        "throttling, " + _join(f"{e * KJ:.1f} kJ in ({s})" for s, e in parts) + " (nominal, rebuilt exactly "
        "from the commands, `runner.idling`), is part of E_idle, a pump-shaft loss, and so is in E_electric. "
        "Counted as the pumps' hydraulic output instead, it would make the nominal E_hydraulic difference against "
        "(c) " + _join(f"{(M[s]['E_hydraulic'] + e - c) * KJ:+.1f} kJ for ({s})" for s, e in parts) + ".\n")


def headline(M, P, mc):
    """The paper's question answered again: the digital pump against the
    variable one, with the Monte Carlo's intervals."""
    lines = []
    for key, name, nominal in (("cycle", "the duty cycle", M), ("paper", "the paper's 20 dm3/min case (every strategy asked for the motor speed at "
                                          "which the motor takes 20 dm3/min)", P)):
        diffs = mc.get(key, {})
        if not diffs:
            continue
        lines.append(f"On {name}:")
        lines.append("")
        lines.append(headline_table(diffs))
        lines.append("")
        for x, y in analysis.HEADLINE:
            for q, lab in analysis.QUANTITIES:
                s = diffs.get((x, y, q))
                if not s:
                    continue
                base = nominal[y][q] if y in nominal else math.nan
                lines.append(
                    f"- {q}, ({x}) against ({y}): {_diff_verdict(s, x, y, lab)}; nominal {s['nominal'] * KJ:+.1f} kJ "
                    f"({100 * s['nominal'] / base:+.1f} % of ({y})'s {base * KJ:.1f} kJ), 90 % interval "
                    f"{s['lo'] * KJ:+.1f} to {s['hi'] * KJ:+.1f} kJ ({100 * s['relative']['lo']:+.1f} to "
                    f"{100 * s['relative']['hi']:+.1f} %)"
                    + ("" if s.get("nominal_inside", True) else "; the nominal run lies outside the interval")
                    + (f"; its ends' Monte Carlo error: with {s['n']} draws the 5th percentile lies within "
                       f"{s['lo_range'][0] * KJ:+.1f} to {s['lo_range'][1] * KJ:+.1f} kJ and the 95th within "
                       f"{s['hi_range'][0] * KJ:+.1f} to {s['hi_range'][1] * KJ:+.1f} kJ, with 90 % confidence "
                       "(distribution-free, from the draws' order statistics; another set of draws gives other "
                       "ends, about that far apart)" if "lo_range" in s else "") + ".")
        lines.append("")
    return "\n".join(lines)


def answer_q4(M, sweep, mc):
    lines = []
    hour = 3600
    for base in ("e", "d"):
        if base not in M:
            continue
        for s in ("a", "b", "c"):
            if s not in M:
                continue
            m, d = M[s], M[base]
            saved = d["E_electric"] - m["E_electric"]
            kw = saved / m["duration"] / 1e3
            iv = (mc or {}).get("cycle", {}).get((s, base, "E_electric"))
            band = (f", 90 % interval {-iv['hi'] * KJ:.0f} to {-iv['lo'] * KJ:.0f} kJ" if iv else "")
            lines.append(
                f"- {m['label']} against {NAMES[base]}: draws {saved * KJ:.0f} kJ less from the wire over the cycle "
                f"({_pct(saved / d['E_electric'])} of {NAMES[base]}'s {d['E_electric'] * KJ:.0f} kJ{band}), "
                f"{kw:.2f} kW on average, {kw * 8:.1f} kWh in an 8 h shift of this cycle.")
    if "c" in M:
        lines.append("")
        lines.append("Where the differences against (c) come from (nominal runs; each term's difference, adding up "
                     "to the difference in E_electric):")
        lines.append("")
        lines.append(decomposition_table(M, [("a", "c"), ("b", "c"), ("a", "e")]))
        lines.append("")
        for s in ("a", "b"):
            if s in M:
                lines.append(f"- ({s}) − (c): the largest terms are {_largest_terms(M, s, 'c')}.")
    diffs = (mc or {}).get("cycle", {})
    if "c" in M and diffs:
        lines.append("")
        parts = []
        for s in ("a", "b"):
            iv = diffs.get((s, "c", "E_electric"))
            if not iv:
                continue
            more = iv["median"] > 0
            parts.append(
                f"({s}) {'costs' if more else 'saves'} {abs(iv['nominal']) * KJ:.1f} kJ "
                f"({100 * abs(iv['relative']['nominal']):.1f} %, "
                f"{abs(iv['nominal']) / M[s]['duration'] * hour / 3.6e6:.3f} kWh an hour of this cycle) "
                f"{'more' if more else 'less'} than (c) from the wire, 90 % interval "
                f"{iv['lo'] * KJ:+.1f} to {iv['hi'] * KJ:+.1f} kJ")
        if parts:
            lines.append("**Answer:** with the loss models on, " + "; ".join(parts) + ". Against a fixed pump with "
                         "an open-centre bypass (e), the fair fixed-pump baseline, " +
                         _join(f"({s}) saves {_pct((M['e']['E_electric'] - M[s]['E_electric']) / M['e']['E_electric'])}"
                               for s in ("a", "b", "c") if s in M and "e" in M) +
                         " of the electric energy. The energy not drawn is also heat not put into the oil, which "
                         "sets the cooler's size.")
    return "\n".join(lines)


def paper_section(paper, mc):
    """The paper's 20 dm3/min case: its own run without and with the losses,
    then the strategies at its operating point."""
    open_loop, P = paper
    lines = []
    rows = ["| run | peak p_p [bar] | (step ending at) [s] | peak p_s [bar] | speed at 2 s [rad/s] | speed at the end "
            "[rad/s] | relief energy [kJ] | relief energy while p_p below p_o | efficiency | wire to load |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for key, r in open_loop.items():
        m, s = r.metrics, r.series
        w2 = float(np.interp(2.0, s["time"], s["motor_speed"]))
        below = _relief_below_opening(s)
        rows.append(f"| {key} | {m['peak_pump_pressure'] * BAR:.1f} | {m['peak_pump_pressure_time']:.2f} "
                    f"| {m['peak_motor_pressure'] * BAR:.1f} | {w2:.1f} | {s['motor_speed'][-1]:.1f} "
                    f"| {m['E_relief'] * KJ:.2f} | {below} | {_pct(m['efficiency'])} | {_pct(m['wire_efficiency'])} |")
    lines.append(f"The paper's own run, as this project reads it (tests/scenarios.json `flow_20lpm`: the paper "
                 f"gives the 20 dm3/min, not which pumps deliver it): pumps 1–3 (14 cm3/rev) at the shaft "
                 f"speed that gives 20 dm3/min, valve open, 60 N.m, no speed loop; first as the paper models it, "
                 f"then with the loss models and the relief valve's opening lag on (and the inverter, which set "
                 f"that speed on the test stand):")
    lines.append("")
    lines += rows
    lines.append("")
    a, b = open_loop.get("paper model"), open_loop.get("with losses")
    if a and b:
        dw = b.series["motor_speed"][-1] - a.series["motor_speed"][-1]
        why = ("the three delivering pumps' own leakage is less than the paper's one conductance for four pumps"
               if b.metrics["E_leakage"] < a.metrics["E_leakage"] else
               "the loss models' slip and friction take more than the paper's leakage and R_0 did")
        lines.append(
            f"With the losses the motor ends {abs(dw):.1f} rad/s {'faster' if dw > 0 else 'slower'} than in the "
            f"paper's model ({b.series['motor_speed'][-1]:.1f} against {a.series['motor_speed'][-1]:.1f} rad/s): "
            f"{why} (E_leakage {b.metrics['E_leakage'] * KJ:.2f} against {a.metrics['E_leakage'] * KJ:.2f} kJ).")
        lines.append("")
    lines.append("Every strategy asked for the speed at which the motor takes 20 dm3/min, against 60 N.m, from rest "
                 "(the table of the cycle's results, for this case):")
    lines.append("")
    lines.append(wire_table(P))
    lines.append("")
    lines.append(dynamics_table(P))
    lines.append("")
    return "\n".join(lines)


def _relief_below_opening(s, p_o=190e5):
    """Share of the relief valve's energy gained in steps whose peak p_p (the
    FMU's peak output, the continuous solution's maximum over the step)
    stays below the opening pressure."""
    e = np.diff(s["E_relief"])
    below = (s["pump_pressure_peak"][1:] < p_o)
    tot = float(np.sum(e))
    return _pct(float(np.sum(e[below])) / tot) if tot > 1e-9 else "–"


def _off_centre(md_vars):
    """The ranges whose middle is not the default: the draws' median then
    need not be the nominal run's."""
    nominal = losses.defaults(md_vars)
    names = []
    for r in losses.RANGES:
        lo, hi = r.bounds(nominal[r.name], md_vars)
        if abs((lo + hi) / 2 - nominal[r.name]) > 0.05 * (hi - lo):
            names.append(f"`{r.name}`")
    if not names:
        return ""
    return (" The ranges of " + _join(names) + " are not centred on their defaults, so the draws' "
            "median differs from the nominal run's difference.")


def mc_section(mc, md_vars, context):
    lines = [
        f"Every draw sets all {len(losses.RANGES)} coefficients below at once, each uniform in its range and "
        f"independent of the others, and runs every strategy with them on the cycle and on the paper's case "
        f"(common random numbers: a difference between two strategies is taken within a draw). "
        f"{mc['draws']} draws on the cycle ({mc['runs']} runs) and {mc['draws_paper']} on the paper's case "
        f"({mc['runs_paper']} runs), {context.get('mc_wall', 0):.1f} s on {context['workers']}"
        + (f"; {len(mc['failed'])} runs failed and their draws are left out" if mc["failed"] else "; no run failed")
        + ". Intervals are the 5th to 95th percentiles of the draws. They span the coefficients' ranges "
        "(published or assumed, as the table says), not the assumptions of \"What the answer rests on\"." + _off_centre(md_vars),
        "",
        losses.ranges_table(md_vars),
        "",
        "Each strategy over the cycle:",
        "",
        "| strategy | E_electric nominal [kJ] | 90 % interval [kJ] | wire to load nominal | 90 % interval "
        "| peak p_p nominal [bar] | 90 % interval [bar] |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    S = mc["cycle_strategies"]
    for s in sorted({k[0] for k in S}):
        e, w, p = S[(s, "E_electric")], S[(s, "wire_efficiency")], S[(s, "peak_pump_pressure")]
        lines.append(f"| {NAMES.get(s, s)} | {e.get('nominal', math.nan) * KJ:.1f} | {e['lo'] * KJ:.1f} to "
                     f"{e['hi'] * KJ:.1f} | {_pct(w.get('nominal', math.nan))} | {_pct(w['lo'])} to {_pct(w['hi'])} "
                     f"| {p.get('nominal', math.nan) * BAR:.0f} | {p['lo'] * BAR:.0f} to {p['hi'] * BAR:.0f} |")
    lines += ["", "Every pair on the cycle (the headline pairs and those against the open-centre baseline):", ""]
    lines.append(headline_table(mc["cycle"], analysis.PAIRS))
    lines.append("")
    draws = next((d["n"] for d in mc["cycle"].values() if "n" in d), 0)
    # Fisher's z: the 95 % half-width of a rank correlation near 0
    noise = 1.96 / math.sqrt(draws - 3) if draws > 3 else math.inf
    for (x, y), rows in mc["sensitivity"].items():
        rows = [r for r in rows if r[0] not in losses.GEAR_FRICTION]
        if rows:
            named, rest = rows[:4], rows[4:]
            line = f"- E_electric ({x}) − ({y}) depends most on " + _join(
                f"`{n}` (rank correlation {rho:+.2f})" for n, rho, _ in named)
            # The cut-off after the fourth is a rank too: say when the
            # next one is within the noise of it.
            if rest and abs(named[-1][1]) - abs(rest[0][1]) < noise:
                line += (f"; the next, `{rest[0][0]}` ({rest[0][1]:+.2f}), is within the noise of the fourth, "
                         "so the four are the largest only as a group")
            lines.append(line + ".")
    if mc["sensitivity"] and draws > 3:
        lines.append(f"- With {draws} draws a rank correlation is known to about ±{noise:.2f}, "
                     "so coefficients closer than that are not ranked against each other (the order within each "
                     "list above is the draws', not a finding).")
    return "\n".join(lines)


def left_out(M, series, alternatives=None, md_vars=None):
    """docs/model.md §13, item by item: which way each effect the model leaves
    out would push the headline differences, with what these runs say about
    how far."""
    lines = []
    # oil temperature: through the viscosity, run directly as an alternative
    warm = next((r for r in alternatives or () if r["label"] == losses.WARM_OIL), None)
    if warm:
        nominal = alternatives[0]  # study.alternative_runs puts the nominal row first
        effect = "moves " + _join([f"({x}) − (c) from {nominal[f'{x}-c'] * KJ:+.1f} to {warm[f'{x}-c'] * KJ:+.1f} kJ"
                                   for x in ("a", "b")]) + " (run directly: \"What the answer rests on\")"
    else:
        effect = "moves the differences by an amount these runs did not measure"
    lines.append(
        "- **Oil temperature (constant oil properties).** Over a working shift the oil warms up; 10 K above the "
        f"paper's 40 °C, HP 46 has about {losses.WARM_VISCOSITY * 1e3:.0f} mPa.s instead of 40. Through the "
        f"viscosity alone (more slip, less viscous friction in every unit) that {effect}.")
    lines.append(
        "- **Air release.** Free air lowers the effective bulk modulus at low pressure, softening the lines: slower "
        "pressure build-up and lower spikes on fast changes, with no first-order effect on the energies. It would "
        "lower the peaks of every strategy, most where the pressure changes fastest.")
    toggles = {s: M[s]["valve_toggles"] for s in ("a", "b") if s in M}
    lines.append(
        "- **Lumped lines, no wave propagation.** Pressure waves in the lines add to the peaks of fast flow changes, "
        "which the digital pump makes at every valve switching (" + _join(f"{n} toggles in ({s})" for s, n in toggles.items())
        + "): a real circuit's peaks may exceed the digital pump's here, more likely than the variable pump's. The energy "
        "answer does not move to first order.")
    relief = {s: M[s]["E_relief"] / max(M[s]["E_electric"], 1e-9) for s in M}
    lines.append(
        "- **No relief valve hysteresis.** It matters only where the relief valve flows: "
        + _join(f"{_pct(v)} of E_electric in {NAMES.get(s, s)}" for s, v in relief.items())
        + ". It leaves the comparison of (a), (b) and (c) where it is and changes (d) alone.")
    bound = {s: M[s]["switching_throttle_bound"] for s in ("a", "b") if "switching_throttle_bound" in M.get(s, {})}
    gaps = {s: M[s]["E_electric"] - M["c"]["E_electric"] for s in bound if "c" in M}
    how_far = ""
    if bound:
        how_far = (" How far: a toggling pump diverts one time constant's worth of its flow to tank, and "
                   "throttled from the pump line's pressure that costs p_p q_i w_p T_v a toggle; summed over these "
                   "runs' toggles, at the pressure and speed of each, that is "
                   + _join(f"{bound[s] * KJ:.1f} kJ in ({s})" + (f" (against its {gaps[s] * KJ:+.1f} kJ from (c))"
                                                                   if s in gaps else "") for s in bound)
                   + " of hydraulic energy, more at the wire. That bounds a valve that moves within the model's "
                   "T_v: it throttles part of that flow, from a pressure that rises or falls as it moves, so its "
                   "cost is a fraction of the bound; a slower valve diverts flow for longer, and the bound grows "
                   "with its time.")
    lines.append(
        "- **On/off valves as first-order lags, without pressure dependence.** A real poppet valve opens against the "
        "pressure more slowly than it closes and throttles while it moves, so each toggle costs energy and a small "
        "pressure spike that the model does not have. That pushes against the digital pump, in proportion to its "
        "toggles (" + _join(f"{n} in ({s})" for s, n in toggles.items()) + " over the cycle): against (a) more "
        "than (b)." + how_far)
    lines.append(
        "- **The variable pump's displacement control: a first-order lag, no pressure-dependent rate limit.** A real "
        "swash plate is moved by a control piston fed from the pump's own flow (a pilot and leakage flow the model "
        "does not charge) and slows down at low pressure. Both push the answer towards the digital pump: (c) would "
        "take more energy and respond more slowly.")
    # (b)'s continuous command is its shaft speed
    w = series["b"].series.get("command") if "b" in series and series["b"].series is not None else None
    b_ramp = ""
    if w is not None and len(w) > 1:
        w = np.asarray(w, float)
        w = w[np.isfinite(w)]
        ke = 0.5 * SHAFT_INERTIA * w ** 2
        up = float(np.sum(np.clip(np.diff(ke), 0, None)))
        mean_n = float(np.mean(w)) / controllers.W_50HZ
        gap = (M["b"]["E_electric"] - M["c"]["E_electric"]) if "c" in M and "b" in M else math.nan
        b_ramp = (f" With an assumed {SHAFT_INERTIA:g} kg.m2 on the pump shaft (motor rotor and four gear pumps), "
                  f"(b)'s speed commands put {up * KJ:.1f} kJ of kinetic energy into the shaft over the cycle "
                  f"({M['b']['command_reversals']} reversals of the speed command). Braked back, that energy "
                  f"returns to the inverter's DC link; what its capacitor cannot hold a braking resistor burns, so "
                  f"up to that much is lost (an upper bound: small swings are buffered and recovered), against "
                  f"(b)'s {gap * KJ:+.1f} kJ difference from (c).")
        # the loss power of a torque growing with n^2 grows with n^3: its mean, not the mean speed's cube;
        # the model's viscous torque grows with n, its power with n^2
        mean_cube = float(np.mean((w / controllers.W_50HZ) ** 3))
        mean_sq = float(np.mean((w / controllers.W_50HZ) ** 2))
        churn = (f" (b)'s shaft turned at {100 * mean_n:.0f} % of 50 Hz on average, so a churning torque growing "
                 f"with the square of speed, whose power grows with its cube, would cost about "
                 f"{100 * mean_cube:.0f} % as much energy in (b) as in the strategies at 50 Hz, where the "
                 f"model's viscous torque, growing with speed, already charges (b) {100 * mean_sq:.0f} %, so the "
                 f"change is about {100 * (1 - mean_cube / mean_sq):.0f} % of (b)'s viscous losses")
    else:
        churn = ""
    lines.append(
        "- **The pump speed imposed (no electric-motor dynamics or slip).** A motor direct on line slows by its slip "
        "(up to 1.7 % at rated load for 1475 of 1500 rpm) as the load grows; the speed loops take that up at a "
        "small cost in flow for every 50 Hz strategy alike. The inverter of (b) has to accelerate and brake the "
        "shaft at every code change, which the imposed speed makes free: that pushes against (b)." + b_ramp)
    lines.append(
        "- **The motor's harmonic losses on the inverter.** The induction motor's map is for a sinusoidal supply; "
        "on the inverter's pulse-width-modulated voltage the motor has further losses (IEC TS 60034-2-3), which "
        "only (b) would carry: this pushes against (b).")
    lines.append(
        "- **Steady-state loss models (no thermal dynamics, no churning growing with the square of speed).** Churning "
        "and windage at 50 Hz load (a), (c), (d) and (e) fully; "
        + (churn.strip() + ": this pushes towards (b)." if churn else "(b) runs slower: this pushes towards (b).")
        + " Warm-up (thermal dynamics) acts through the viscosity, as above; how far the oil warms depends on the "
        "losses, which are largest for (d) and (e).")
    lines.append(
        "- **No mixed friction at low speed.** In the Wilson form the gear pumps' hydro-mechanical efficiency rises "
        "as speed falls (the viscous term shrinks); measured external gear pumps lose efficiency at low speed and "
        "high pressure instead, where the film thins (Michael, Khalid, Wanke, SAE 2012-01-2041). (b) runs its "
        "pumps slowest: this pushes against (b).")
    lines.append(
        "- **No compressibility slip.** A displacement unit also loses the oil compressed in its trapped volumes "
        "and not delivered (McCandlish and Dorey 1984: about p w D (V_r + 1/2) / E, some 2 % of flow at 190 bar), "
        "which the piston pump pays on its full displacement at any stroke and an idling gear pump not at all: "
        "this pushes towards the digital pump, against (c) most at part stroke.")
    lines.append(
        "- **Inverter losses that follow current only.** The inverter's loss a0 + a1 i + a2 i^2 has no part that "
        "follows power or output frequency, where a rectifier's and DC link's losses follow the power drawn: at low "
        "speed and load it overstates them. Only (b) has an inverter: this pushes towards (b).")
    lines += _shared_limits(series, md_vars)
    return "\n".join(lines)


def _shared_limits(series, md_vars):
    """The items of docs/model.md §13 that act on every strategy much
    alike, with how near these runs come to them."""
    runs = {s: r.series for s, r in (series or {}).items() if getattr(r, "series", None) is not None}

    def extreme(keys, f):
        vals = {s: f([float(f(np.asarray(ser[k], float))) for k in keys if k in ser]) for s, ser in runs.items()
                if any(k in ser for k in keys)}
        return vals

    lines = ["- **No static friction above the running friction at break-away.** The hydraulic motor and its load "
             "would need a little more pressure to start from rest, at each of the cycle's starts and for every "
             "strategy alike (they share the motor and the load): no first-order effect on the differences."]
    low = extreme(("pump_pressure", "motor_pressure"), min)
    if low:
        s_low = min(low, key=low.get)
        where = ("no line falls below vacuum (-1.013 bar gauge) in these runs, so it does not act here"
                 if low[s_low] > -1.013e5 else
                 "the lines fall below vacuum (-1.013 bar gauge) in " + _join(
                     f"({s})" for s, v in low.items() if v <= -1.013e5) + ", where the model overstates the "
                 "braking torque a little")
        lines.append(f"- **No cavitation.** The make-up valves' orifice law lets a line fall below absolute vacuum "
                     f"when the motor is overrun; the lowest line pressure here is {low[s_low] * BAR:.2f} bar, in "
                     f"({s_low}): {where}.")
    fast = extreme(("motor_speed",), max)
    if fast:
        lines.append("- **Nothing limits the motor's speed.** The speed loops hold it to the demand; the fastest "
                     "run reaches " + f"{max(fast.values()):.0f} rad/s, every strategy within "
                     f"{max(fast.values()) - min(fast.values()):.1f} rad/s of it: no effect on the differences.")
    torque = extreme(("pump_shaft_torque",), max)
    if torque and md_vars is not None and "emotor_rated_power" in md_vars:
        rated = float(md_vars["emotor_rated_power"].start) / float(md_vars["emotor_rated_speed"].start)
        over = [s for s, v in torque.items() if v > 1.5 * rated]
        lines.append(
            f"- **No electric-motor torque limit.** Above 150 % of its rated torque ({1.5 * rated:.0f} N.m) the "
            f"motor's loss map is held at its edge and the motor goes on delivering; the pump shaft's largest "
            f"torque here is {max(torque.values()):.0f} N.m, in ({max(torque, key=torque.get)}): "
            + ("no run goes beyond the map, so it does not act here." if not over else
               _join(f"({s})" for s in over) + " go beyond it, where the model understates the motor's losses "
               "(and a real motor would stall or trip): this pushes against them."))
    return lines


LIMITS = """\
- The loss models are steady-state maps of the kind docs/model.md §9 cites, with coefficients that are either
  published ranges or assumed ±ranges (the Monte Carlo's table says which); no measured map of the paper's own
  pumps, motor or drive.
- The open-centre baseline (e) is half FMU, half post-processing: its bypass valve cannot be built from the FMU's
  inputs (the relief valve's opening pressure is a fixed parameter), so the FMU models its metered flow and the
  runner adds the bypassed flow's power, the four pumps' friction at 50 Hz and the electric motor's loss, from
  the FMU's own outputs and the formulas of docs/model.md §9.2 and §9.6 (`study/controllers.py` OpenCentre,
  `study/runner.py` open_centre). Its per-step energies use the step means of pressure and torque.
- Valve dynamics: the on/off valves and the swash plate are first-order lags of one time constant each,
  the same for opening and closing; the proportional valve is instantaneous.
- The load resists: no overrunning load, so the cycle has no lowering and no braking energy to recover.
- The motor's inertia is the paper's test-stand value, so a load step shows as a speed spike no supply can
  prevent; a machine's own inertia would smooth those and also average a digital pump's flow steps.
- Ideal, noise-free measurements of speed and both pressures; the controllers use the nominal model data, not
  the loss models' slip (their integrators take up the difference).
- The requirements judged in Q1 and Q3 are assumptions of this study, not the paper's.
- Q5 of the paper (reliability, safety, ecology) is not answered: the model has none of it, beyond the
  energy saved.
"""


def alternatives_section(rows):
    """The answer under the assumptions the Monte Carlo does not span
    (study.alternative_runs), one at a time."""
    lines = [
        "The Monte Carlo moves each coefficient around its own default, independently of the others, so it "
        "cannot span a different relation between two units' defaults, and no source fixes these: how much the "
        "gear pumps churn (`gear_pump_viscous`, C_v,g) against the piston pump (`piston_pump_viscous`, C_v,a), "
        "and how much each slips beyond the ranges it draws (the piston pump's 0.3 to 1.3 times its default, the gear pumps' ±30 %); nor can it reach an oil warmer than its sampled 32–51 mPa.s. Each alternative below is taken alone, on the cycle (the strategies it touches "
        "run again, the others' nominal runs are kept):",
        "",
        "| assumption | E_electric (a) − (c) [kJ] | relative to (c) | E_electric (b) − (c) [kJ] | relative to (c) |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['label']} | {r['a-c'] * KJ:+.1f} | {100 * r['a-c'] / r['c']:+.1f} % "
                     f"| {r['b-c'] * KJ:+.1f} | {100 * r['b-c'] / r['c']:+.1f} % |")
    def range_of(k):
        v = [r[k] for r in rows]
        lo, hi = min(v), max(v)
        sign = ("positive in every row" if lo > 0 else "negative in every row" if hi < 0 else
                f"of either sign ({sum(1 for x in v if x < 0)} of {len(v)} rows negative)")
        return f"{lo * KJ:+.1f} to {hi * KJ:+.1f} kJ, {sign}"

    lines += ["", f"So (a) − (c) ranges over {range_of('a-c')}, and (b) − (c) over {range_of('b-c')}: their "
              "size rests on these assumptions as much as on the coefficients the Monte Carlo draws, and the "
              "90 % intervals above hold for the defaults' relations only."]
    return "\n".join(lines)


def write(path, M, sweep, figures, context, paper=None, mc=None, md_vars=None, series=None, alternatives=None):
    """Write the Markdown report to `path`.  `M`: {strategy: metrics} of the
    main runs; `sweep`: the sweep's metrics; `figures`: {key: file name};
    `context`: what was run (cycle, command, times); `paper`: (open-loop
    results, {strategy: metrics}) of the 20 dm3/min case; `mc`: the Monte
    Carlo's summaries (study.write_outputs); `series`: the main runs'
    Results."""
    cyc = context["cycle"]
    failed = [m for m in sweep if "error" in m]
    P = paper[1] if paper else {}
    mc = mc or {}
    out = [
        "# Efficiency study: \"digital\" against traditional hydrostatic transmission, with the losses",
        "",
        f"Generated by `{context['command']}` in {context['wall']:.1f} s "
        f"({context['n_runs']} simulations: {len(M)} main runs, {context.get('n_paper', 0)} of the paper's case, "
        f"{context.get('n_alternatives', 0)} for \"What the answer rests on\", a sweep of {len(sweep)} and a "
        f"Monte Carlo of {mc.get('runs', 0) + mc.get('runs_paper', 0)} on {context['workers']}). FMUs: "
        + "; ".join(f"`{k}` {v}" for k, v in context["fmus"].items()) + ".",
        "",
        "The seed paper's question (Jan, Kędzia, Śliwiński): what does a \"digital\" pump of four switched gear "
        "pumps save against the traditional supplies? Every run here has the loss models of docs/model.md §9 on "
        "(gear and piston pumps' slip and friction, the idling gear pumps' unloading valves, the hydraulic motor, "
        "the 11 kW induction motor and, for (b), the inverter) and the relief valve's opening lag (§6.3), so a "
        "relief valve below its opening pressure closes, at its closing time constant (by default its opening "
        "one, 0.2 s), instead of discharging on at eq. 5's lagged flow. Each strategy is a controller "
        "outside the FMU sampled every 10 ms (the communication step); every number below is computed from the "
        "FMUs' energy and peak outputs and time series. Peaks are the FMUs' peak outputs (the maximum of the "
        "continuous solution over each step), not samples.",
        "",
        "## The answer, with its uncertainty",
        "",
        "The electric energy from the wire (E_electric) and the hydraulic energy the pumps deliver into the pump "
        "line (E_hydraulic) of the digital pump, (a) at 50 Hz and (b) on the inverter, against the "
        "variable-displacement pump (c); positive: the digital pump takes more. Nominal: the FMUs' default "
        "coefficients; intervals: the Monte Carlo over the loss coefficients (below). The intervals are the "
        "spread over ranges drawn around the defaults, most of them assumed (see the Monte Carlo's table), not a "
        "confidence in the real machine: \"What the answer rests on\" below shows how far the defaults' own "
        "relations move them. (a) is compared on energy although it misses the assumed speed requirement on holds "
        "and on the creep (Q1).",
        "",
        headline(M, P, mc) if mc else "(no Monte Carlo)",
        unloading_note(M),
    ]
    if alternatives:
        out += ["### What the answer rests on", "", alternatives_section(alternatives), ""]
    out += [
        "## Duty cycle",
        "",
        f"`{cyc.name}`: {cyc.description}",
        "",
        cyc.table(),
        "",
        "## Strategies",
        "",
        "All five share one speed loop: flow demand = q_s × (speed demand + PI on the speed error) + leakage "
        "estimated from the measured pressures; they differ in how they realise it. The PI gains (kp = 0.05, "
        "ki = 4 /s, crossover near 0.6 Hz) are kept low because the flow-to-speed path has the lightly damped "
        "20 Hz mode of the line compliance against the motor. Commands are held over each step; a stop demand "
        "(below 0.5 rad/s) asks for no flow and resets the integrator. See `study/controllers.py`.",
        "",
        "- **(a) digital pump, 50 Hz**: pump code 0..15 (bit i-1 = pump i, 2/4/8/16 cm3/rev) nearest the flow "
        "demand, changed only when the demand is 0.6 of a step away and at least 40 ms after the last change; "
        "distribution valve fully open; motor direct on line.",
        "- **(b) digital pump + inverter**: the smallest code that can deliver the demand at 50 Hz, and the shaft "
        "speed (10..50 Hz, ramp 0→50 Hz in 0.5 s) that makes it deliver it exactly, idling at 10 Hz when no flow is "
        "demanded; `inverter = true`, so the inverter's losses are charged. (a) and (b) estimate the pump line's "
        "leakage from the pumps that deliver (each leaks only while it delivers, docs/model.md §9.2).",
        "- **(c) variable-displacement pump, 50 Hz** (HydrostaticTransmission.fmu): displacement command = flow "
        "demand / (w_p D_max), D_max = 30 cm3/rev, swash plate lag 50 ms.",
        "- **(d) full flow, throttled, excess over the relief valve**: all four pumps at 50 Hz, the distribution "
        "valve's opening = flow demand / flow of the fully open valve at the measured pressure drop; the relief "
        "valve takes the rest at 190 bar. No one would build it; it is kept as the worst case.",
        "- **(e) fixed pump, open-centre bypass** (the fair fixed-pump baseline): all four pumps at 50 Hz, the "
        f"excess unloaded to tank by a bypass valve that holds the pump pressure a margin "
        f"({losses.BYPASS_MARGIN * BAR:g} bar nominal, 5–15 bar in the Monte Carlo) over the motor line. The FMU "
        "cannot model that valve with its own inputs: its only path from the pump line to tank is the relief valve, "
        "whose opening pressure is a fixed parameter that cannot follow the load during a run. So the digital FMU "
        "models the metered part (the four pumps always delivering, `pump_speed` standing in for the metered flow, "
        "the distribution valve opened to pass it at the margin, the four pumps' slip as the pump line's leakage), "
        "and the runner adds the bypassed flow at the pump pressure (never below the margin), the four pumps' "
        "friction at 50 Hz and the electric motor's loss from the FMU's outputs with the formulas of docs/model.md "
        "§9.2 and §9.6. The valve's opening uses the nominal leakage (slip times displacement over viscosity), so "
        "in a draw whose slip or viscosity is not the nominal one the margin actually held drifts (about 9 bar at "
        "slip +30 %, 11 bar at −30 %; 9.3 and 10.7 bar at the viscosity range's ends, 8.4 to 11.8 bar at its "
        "corners), which a real compensator would not do; at about 7 kJ a bar that moves (e)'s E_electric by up to "
        "about ±12 kJ, small beside what the others save against it.",
        "",
        "## Results over the cycle (nominal coefficients)",
        "",
        "Hydraulic energy (E_pump + E_makeup = E_load + E_shaft + E_relief + E_valve + E_leakage + E_friction + "
        "E_motor_friction + ΔE_stored; the defect is the worst over the run, relative to max(E_pump, 1 J); "
        "E_hydraulic = E_pump + the bypassed flow's power of (e)):",
        "",
        energy_table(M),
        "",
        "Pump shaft and wire (E_electric = E_hydraulic + pump friction + idling pumps + electric motor + inverter; "
        "the defect is that balance's worst over the run):",
        "",
        wire_table(M),
        "",
        "Speed tracking, pressures and switching (peak p_p: the FMU's peak output; sampled max: the largest "
        "10 ms sample, for comparison):",
        "",
        dynamics_table(M),
        "",
    ]
    for key, title in (("speed", "Motor speed against the demand"), ("pressures", "Pressures"),
                       ("losses", "Cumulative energy by kind")):
        if key in figures:
            out += [f"![{title}]({figures[key]})", ""]
    if paper:
        out += ["## The paper's 20 dm3/min case (its figures 7 and 8)", "", paper_section(paper, mc)]
        if "paper" in figures:
            out += [f"![The paper's 20 dm3/min case]({figures['paper']})", ""]
    if mc:
        out += ["## Monte Carlo over the loss coefficients", "", mc_section(mc, md_vars or {}, context), ""]
        for key, title in (("mc", "Monte Carlo: differences and efficiencies"),
                           ("sensitivity", "Monte Carlo: what the differences depend on")):
            if key in figures:
                out += [f"![{title}]({figures[key]})", ""]
    out += [
        "## The paper's questions",
        "",
        "### 1. Does the digital transmission meet the requirements for the power supply and control of "
        "multi-source drives?",
        "",
        answer_q1(M),
        "",
        "### 2. What is the energy efficiency after the change?",
        "",
        answer_q2(M, sweep, mc),
        "",
        "### 3. Do the dynamic parameters meet the requirements?",
        "",
        answer_q3(M, sweep),
        "",
        "### 4. What savings result?",
        "",
        answer_q4(M, sweep, mc),
        "",
        "## Sweep",
        "",
        f"{len(sweep)} runs on Dask ({context['workers']}), {context['sweep_wall']:.1f} s, nominal coefficients. "
        f"Load–speed grid: every strategy at constant loads and with the cycle's speed demand scaled "
        f"(same segments and times). Dynamics grid: the on/off valves' (or swash plate's) time constant and the "
        f"relief valve's; peaks from the peak outputs.",
        "",
    ]
    if failed:
        out += [f"**{len(failed)} runs failed:**", ""] + [f"- {m['strategy']} {m.get('case')}: {m['error']}"
                                                        for m in failed] + [""]
    out += [sweep_table(sweep), ""]
    if "sweep" in figures:
        out += [f"![Sweep: efficiency and speed error against load]({figures['sweep']})", ""]
    out += [dynamics_sweep_table(sweep), ""]
    if "dynamics" in figures:
        out += [f"![Sweep: actuator and relief valve time constants]({figures['dynamics']})", ""]
    out += ["## What the model still leaves out, and which way each would push the answer", "",
            "docs/model.md §13, item by item:", "", left_out(M, series or {}, alternatives, md_vars), "",
            "## Limits of this study", "", LIMITS]
    path.write_text("\n".join(out))
