"""The study's report: Markdown tables, PNG figures, and the paper's
questions 1-4 answered in text that is written from the computed numbers
(so it changes when they do).

Requirements for Q1 and Q3: the paper states none, so the ones judged here
are stated in `REQUIREMENTS` and printed with the answers.
"""

import numpy as np

from . import controllers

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

LOSS_KINDS = (("E_relief", "relief valve"), ("E_valve", "throttling in the distribution valve"),
              ("E_leakage", "leakage"), ("E_friction", "motor friction"))
YMAX_BAR = 260  # pressure plots: the working range, so one start-up spike does not flatten the rest
COLORS = {"a": "tab:blue", "b": "tab:green", "c": "tab:orange", "d": "tab:red"}


def _pct(x):
    return f"{100 * x:.1f} %"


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
    fig, axes = plt.subplots(len(results), 1, figsize=(11, 2.3 * len(results)), sharex=True, sharey=True)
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
        ax.plot(t, r.series["pump_pressure"] * BAR, color=COLORS[s], lw=1.4, label="pump line p_p")
        ax.plot(t, r.series["motor_pressure"] * BAR, color="k", lw=0.5, alpha=0.8, label="motor line p_s")
        ax.axhline(190, color="gray", ls=":", lw=1, label="relief setting")
        ax.set_ylim(-5, YMAX_BAR)
        peak = r.metrics["peak_pump_pressure"] * BAR
        note = f" (off scale at t = {r.metrics['peak_pump_pressure_time']:.2f} s)" if peak > YMAX_BAR else ""
        return f"{r.metrics['label']}: peak p_p {peak:.0f} bar{note}"

    _one_row_per_strategy(results, path, draw, "bar", "time [s] (sampled at the 10 ms communication points)")


def plot_losses(results, path):
    plt = _plt()
    fig, axes = plt.subplots(1, len(results), figsize=(3.2 * len(results), 4), sharey=True)
    kinds = [("E_load", "work on the load")] + list(LOSS_KINDS)
    colors = ["tab:green", "tab:red", "tab:purple", "tab:brown", "tab:gray"]
    for ax, (s, r) in zip(np.atleast_1d(axes), results.items()):
        t = r.series["time"]
        ax.stackplot(t, *[r.series[k] * KJ for k, _ in kinds], labels=[lab for _, lab in kinds], colors=colors)
        ax.plot(t, r.series["E_pump"] * KJ, "k", lw=1, label="E_pump (drawn)")
        ax.set_title(r.metrics["label"], fontsize=9)
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("cumulative energy [kJ]")
    np.atleast_1d(axes)[0].legend(loc="upper left", fontsize=7)
    _save(plt, fig, path)


def plot_sweep(sweep, path):
    plt = _plt()
    ok = [m for m in sweep if "error" not in m and m.get("tag") == "load-speed"]
    speeds = sorted({m["speed_scale"] for m in ok})
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for s in sorted({m["strategy"] for m in ok}):
        label = next(m["label"] for m in ok if m["strategy"] == s)
        for v in speeds:
            pts = sorted((m["load_level"], m["efficiency"], m["speed_rms"]) for m in ok
                         if m["strategy"] == s and m["speed_scale"] == v)
            if not pts:
                continue
            L, eff, err = map(np.array, zip(*pts))
            top = v == max(speeds)
            kw = dict(color=COLORS.get(s), lw=2 if top else 0.8, alpha=1 if top else 0.35,
                      label=label if top else None, marker="o" if top else None, ms=3)
            axes[0].plot(L, 100 * eff, **kw)
            axes[1].plot(L, err, **kw)
    axes[0].set_ylabel("efficiency E_load / E_pump [%]")
    axes[1].set_ylabel("speed error, RMS over the cycle [rad/s]")
    for ax in axes:
        ax.set_xlabel("load torque (constant over the cycle) [N.m]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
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
    axes[1].set_ylabel("peak pump-line pressure [bar]")
    axes[1].set_title("solid: actuator 20 ms; dotted: the other actuator times", fontsize=9)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    _save(plt, fig, path)
    return True


# --- tables ------------------------------------------------------------------

def energy_table(M):
    rows = ["| strategy | E_pump drawn [kJ] | E_load [kJ] | relief [kJ] | valve [kJ] | leakage [kJ] | friction [kJ] "
            "| make-up [kJ] | ΔE_stored [kJ] | efficiency | balance defect |",
            "|---|" + "---:|" * 10]
    for s, m in M.items():
        rows.append(f"| {m['label']} | {m['E_pump'] * KJ:.1f} | {m['E_load'] * KJ:.1f} | {m['E_relief'] * KJ:.2f} "
                    f"| {m['E_valve'] * KJ:.2f} | {m['E_leakage'] * KJ:.1f} | {m['E_friction'] * KJ:.2f} "
                    f"| {m['E_makeup'] * KJ:.1e} | {m['dE_stored'] * KJ:.4f} | {_pct(m['efficiency'])} "
                    f"| {m['balance_defect']:.1e} |")
    return "\n".join(rows)


def dynamics_table(M):
    rows = ["| strategy | speed error RMS [rad/s] | max abs [rad/s] | IAE [rad] | RMS on holds | RMS creep "
            "| RMS accelerating | max on load changes | peak p_p [bar] | peak p_s [bar] | on/off valve toggles "
            "| continuous-command reversals |",
            "|---|" + "---:|" * 11]
    for s, m in M.items():
        rev = f"{m['command_reversals']} ({m['command_name']})" if m["command_name"] else "–"
        rows.append(f"| {m['label']} | {m['speed_rms']:.2f} | {m['speed_max_abs']:.1f} | {m['speed_iae']:.1f} "
                    f"| {m['speed_rms_hold']:.2f} | {m['speed_rms_creep']:.2f} | {m['speed_rms_accelerate']:.2f} "
                    f"| {m['speed_max_load_change']:.1f} | {m['peak_pump_pressure'] * BAR:.0f} "
                    f"| {m['peak_motor_pressure'] * BAR:.0f} | {m['valve_toggles']} | {rev} |")
    return "\n".join(rows)


def sweep_table(sweep):
    ok = [m for m in sweep if "error" not in m and m.get("tag") == "load-speed"]
    if not ok:
        return "(no load-speed sweep runs)"
    strategies = sorted({m["strategy"] for m in ok})
    labels = {s: next(m["label"] for m in ok if m["strategy"] == s) for s in strategies}
    keys = sorted({(m["load_level"], m["speed_scale"]) for m in ok})
    by = {(m["strategy"], m["load_level"], m["speed_scale"]): m for m in ok}
    rows = ["| load [N.m] | speed scale | " + " | ".join(f"{labels[s]}: efficiency / RMS error [rad/s]"
                                                      for s in strategies) + " |",
            "|---:|---:|" + "---:|" * len(strategies)]
    for L, v in keys:
        cells = []
        for s in strategies:
            m = by.get((s, L, v))
            cells.append(f"{_pct(m['efficiency'])} / {m['speed_rms']:.2f}" if m else "–")
        rows.append(f"| {L:g} | {v:g} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def dynamics_sweep_table(sweep):
    ok = [m for m in sweep if "error" not in m and m.get("tag") == "dynamics"]
    if not ok:
        return "(no dynamics sweep runs)"
    rows = ["| strategy | actuator time constant [ms] | relief T_z [ms] | RMS on holds [rad/s] "
            "| max on load changes [rad/s] | peak p_p [bar] | E_relief [kJ] | efficiency | valve toggles |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for m in sorted(ok, key=lambda m: (m["strategy"], m["actuator_time_constant"], m["relief_time_constant"])):
        rows.append(f"| {m['label']} | {1e3 * m['actuator_time_constant']:g} | {1e3 * m['relief_time_constant']:g} "
                    f"| {m['speed_rms_hold']:.2f} | {m['speed_max_load_change']:.1f} "
                    f"| {m['peak_pump_pressure'] * BAR:.0f} | {m['E_relief'] * KJ:.2f} | {_pct(m['efficiency'])} "
                    f"| {m['valve_toggles']} |")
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
        out.append(f"the speed on holds ({m['speed_rms_hold']:.2f} rad/s RMS > {R['hold_rms']:g})")
    if not v["creep"]:
        out.append(f"the creep ({m['speed_rms_creep']:.2f} rad/s RMS > {R['creep_rms']:g})")
    if not v["peak"]:
        out.append(f"the peak pressure ({m['peak_pump_pressure'] * BAR:.0f} bar > "
                   f"{R['peak_pressure'] * BAR:.0f} bar, at t = {m['peak_pump_pressure_time']:.2f} s, "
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
    trad_ok = [s for s in ("c", "d") if s in M and not _failed(M[s])]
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
                      if trad_ok else " (Neither traditional supply meets them either.)"))
    return "\n".join(lines)


def answer_q2(M, sweep):
    lines = []
    parts = [f"{m['label']} {_pct(m['efficiency'])}" for m in M.values()]
    lines.append("Over the cycle, the share of the pumps' hydraulic energy E_pump that reaches the load "
                 "(E_load / E_pump): " + "; ".join(parts) + ".")
    digital = [s for s in ("a", "b") if s in M]
    best = max(digital, key=lambda s: M[s]["efficiency"]) if digital else None
    if "d" in M and best:
        d = M["d"]
        lines.append(
            f"Replacing full flow and throttling (d) by the digital pump ({best}) changes the efficiency "
            f"from {_pct(d['efficiency'])} to {_pct(M[best]['efficiency'])}, "
            f"{M[best]['efficiency'] / max(d['efficiency'], 1e-12):.1f} times; "
            f"(d) loses {_pct(d['E_relief'] / d['E_pump'])} of what it draws over the relief valve, "
            f"{_pct(d['E_valve'] / d['E_pump'])} in the distribution valve and "
            f"{_pct(d['E_leakage'] / d['E_pump'])} in leakage, its pump line being held at the relief pressure.")
    if "c" in M:
        for s in digital:
            gap = M[s]["efficiency"] - M["c"]["efficiency"]
            lines.append(
                f"Against the variable-displacement pump (c), {M[s]['label']} is {abs(100 * gap):.1f} points "
                f"{'higher' if gap > 0 else 'lower'}; leakage takes {_pct(M[s]['E_leakage'] / M[s]['E_pump'])} of "
                f"its E_pump against {_pct(M['c']['E_leakage'] / M['c']['E_pump'])} for (c), whose pump-line "
                f"leakage conductance is half the gear pumps' (2.7e-12 against 5.4e-12 m3/(s.Pa)).")
    ok = _sweep_by(sweep)
    if ok:
        lines.append("")
        lines.append(f"Across the sweep ({len(ok)} runs: constant loads "
                     f"{min(m['load_level'] for m in ok):g}–{max(m['load_level'] for m in ok):g} N.m, the cycle's "
                     f"speeds scaled by {min(m['speed_scale'] for m in ok):g}–{max(m['speed_scale'] for m in ok):g}):")
        for s in sorted({m["strategy"] for m in ok}):
            e = [m["efficiency"] for m in ok if m["strategy"] == s]
            lab = next(m["label"] for m in ok if m["strategy"] == s)
            lines.append(f"- {lab}: {_pct(min(e))} to {_pct(max(e))}")
        by = {(m["strategy"], m["load_level"], m["speed_scale"]): m["efficiency"] for m in ok}
        for s in ("a", "b"):
            diffs = [by[(s, L, v)] - by[("c", L, v)] for (x, L, v) in by if x == s and ("c", L, v) in by]
            if diffs:
                lines.append(f"- ({s}) minus (c) at the same operating point: {100 * min(diffs):+.1f} to "
                             f"{100 * max(diffs):+.1f} points")
        lines.append("")
        lines += _sweep_trends(ok)
    if "c" in M and digital:
        gaps = [100 * (M[s]["efficiency"] - M["c"]["efficiency"]) for s in digital]
        lines.append("")
        lines.append(
            "**Answer:** on this cycle the digital pump turns "
            + _join(f"{_pct(M[s]['efficiency'])} ({s})" for s in digital)
            + " of its hydraulic energy into work, "
            + _span(gaps, "{:+.1f}")
            + f" points against the variable-displacement pump ({_pct(M['c']['efficiency'])})"
            + (f", and {min(M[s]['efficiency'] for s in digital) / max(M['d']['efficiency'], 1e-12):.1f} times "
               f"the efficiency of full flow with throttling ({_pct(M['d']['efficiency'])})" if "d" in M else "")
            + ".")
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
        vs_load = [(m["load_level"], m["efficiency"]) for m in ok if m["strategy"] == s and m["speed_scale"] == v_top]
        vs_speed = [(m["speed_scale"], m["efficiency"]) for m in ok if m["strategy"] == s and m["load_level"] == L_mid]
        key = (_trend(vs_load), _trend(vs_speed))
        groups.setdefault(key, []).append((s, sorted(vs_load)))
    for (tl, ts), members in groups.items():
        names = _join(f"({s})" for s, _ in members)
        ranges = "; ".join(f"({s}) {_pct(p[0][1])} at {p[0][0]:g} N.m → {_pct(p[-1][1])} at {p[-1][0]:g} N.m"
                           for s, p in members if p)
        why = ""
        if tl < 0:
            why = (" (the leakage power G p^2 grows with the square of the pressure, the useful power M w only "
                   "linearly with it)")
        elif tl > 0:
            why = (" (the drawn power is fixed by the full flow at the relief pressure, so a higher load puts more "
                   "of it to use)")
        else:
            peaks = _join(f"({s}) at {max(p, key=lambda x: x[1])[0]:g} N.m" for s, p in members if p)
            why = (f", peaking ({peaks}): the motor's viscous friction R_0 w^2, which does not depend on the load, "
                   "weighs most at light loads, the leakage G p^2 at heavy ones")
        out.append(f"- For {names} the efficiency {words[tl]} with load{why} ({ranges}, speeds x{v_top:g}) and "
                   f"{words[ts]} with speed (at {L_mid:g} N.m).")
    return out


def answer_q3(M, sweep):
    lines = []
    for s, m in M.items():
        sw = ""
        if m["valve_toggles"]:
            rate = m["valve_toggles"] / m["duration"] * 3600
            sw = (f"; {m['valve_toggles']} on/off valve toggles in {m['duration']:g} s, {rate:.0f} an hour, so a "
                  f"valve rated {VALVE_LIFE:.0e} switchings lasts about {VALVE_LIFE / rate * 4:.0f} hours if the "
                  f"toggles were spread evenly over the four valves")
        start = ""
        if m["peak_pump_pressure_kind"] == "stop" and m["peak_pump_pressure_time"] < 1.0:
            start = (" (the start: flow against the closed distribution valve before the inertial relief valve "
                     "has opened)")
        lines.append(
            f"- {m['label']}: {m['speed_rms_accelerate']:.2f} rad/s RMS while accelerating, "
            f"{m['speed_rms_decelerate']:.2f} while decelerating, worst {m['speed_max_load_change']:.0f} rad/s on a "
            f"load change; peak pump line {m['peak_pump_pressure'] * BAR:.0f} bar at t = "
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


def answer_q4(M, sweep):
    lines = []
    hour = 3600
    if "d" in M:
        for s in ("a", "b", "c"):
            if s not in M:
                continue
            m, d = M[s], M["d"]
            saved = d["E_pump"] - m["E_pump"]
            kw = saved / m["duration"] / 1e3
            lines.append(
                f"- {m['label']} against (d): draws {saved * KJ:.0f} kJ less over the cycle "
                f"({_pct(saved / d['E_pump'])} of (d)'s {d['E_pump'] * KJ:.0f} kJ), {kw:.2f} kW on average, "
                f"{kw * 8:.1f} kWh in an 8 h shift of this cycle: relief losses {d['E_relief'] * KJ:.0f} → "
                f"{m['E_relief'] * KJ:.1f} kJ, throttling {d['E_valve'] * KJ:.0f} → {m['E_valve'] * KJ:.1f} kJ, "
                f"leakage {d['E_leakage'] * KJ:.0f} → {m['E_leakage'] * KJ:.0f} kJ (the pump line is no longer "
                f"held at the relief pressure).")
    if "c" in M:
        for s in ("a", "b"):
            if s in M:
                m, c = M[s], M["c"]
                diff = c["E_pump"] - m["E_pump"]
                dleak = c["E_leakage"] - m["E_leakage"]
                share = "almost all of it" if abs(dleak) >= 0.8 * abs(diff) else f"{_pct(abs(dleak / diff))} of it"
                lines.append(
                    f"- {m['label']} against (c): {'saves' if diff > 0 else 'costs'} {abs(diff) * KJ:.1f} kJ "
                    f"({_pct(abs(diff) / c['E_pump'])} of (c)'s draw), {abs(diff) / m['duration'] * hour / 3.6e6:.3f} "
                    f"kWh an hour {'less' if diff > 0 else 'more'}; {share} leakage "
                    f"({m['E_leakage'] * KJ:.1f} against {c['E_leakage'] * KJ:.1f} kJ).")
    lines.append("")
    digital = [s for s in ("a", "b") if s in M]
    if "c" in M and digital:
        rel = {s: (M[s]["E_pump"] - M["c"]["E_pump"]) / M["c"]["E_pump"] for s in digital}
        lines.append(
            "The savings the model shows against (d) are throttling and relief losses, i.e. flow produced and not "
            "used. Against the variable pump, which does not produce it either, the digital pump draws "
            + _join(f"{100 * abs(r):.1f} % {'more' if r > 0 else 'less'} ({s})" for s, r in rel.items())
            + " in this model" + (", for its gear pumps' higher leakage." if all(r > 0 for r in rel.values()) else "."))
    lines.append(
        "What a digital pump is expected to save beyond that is outside the model: the idle gear pumps' and a "
        "partly-stroked piston pump's mechanical losses, the electric motor and inverter at part speed and load "
        "in (b), and the cost and robustness of four gear pumps and on/off valves against a piston pump with its "
        "displacement control or a proportional valve. The energy not drawn is also heat not put into the oil, "
        "which sets the cooler's size.")
    if "d" in M and "b" in M:
        lines.append("")
        b, d = M["b"], M["d"]
        saved = d["E_pump"] - b["E_pump"]
        throttling = (d["E_relief"] + d["E_valve"]) - (b["E_relief"] + b["E_valve"])
        txt = (f"**Answer:** against a fixed pump with a proportional valve, the digital pump with inverter saves "
               f"{_pct(saved / d['E_pump'])} of the drawn energy on this cycle, {_pct(throttling / saved)} of the "
               f"saving being relief and throttling losses avoided and "
               f"{_pct((d['E_leakage'] - b['E_leakage']) / saved)} leakage (a lower pump-line pressure)")
        if "c" in M:
            vs_c = M["c"]["E_pump"] - M["b"]["E_pump"]
            txt += ("; against a variable-displacement pump " +
                    (f"it saves {_pct(vs_c / M['c']['E_pump'])}" if vs_c > 0 else
                     f"it saves no energy in the model ({_pct(-vs_c / M['c']['E_pump'])} more drawn)") +
                    ", the other savings being in the losses and costs not modelled")
        lines.append(txt + ".")
    return "\n".join(lines)


LIMITS = """\
- No electric side: the induction motor's and the inverter's losses (which depend on speed and load and
  are what (b)'s choice of the highest feasible speed is meant to help) are not modelled; E_pump is the
  pumps' hydraulic power p_p Q_p, so the efficiencies are hydraulic, from the pump outlet to the load.
- No pump mechanical losses (friction, churning, the idling gear pumps' drag, the piston pump's losses at
  small displacement); leakage is laminar and lumped into one conductance per line, independent of speed
  and displacement.
- Valve dynamics: the on/off valves and the swash plate are first-order lags of one time constant each,
  the same for opening and closing (so a code change such as 7 → 8, which moves all four valves, gives no
  flow glitch here, as it would with unequal opening and closing times); the proportional valve is
  instantaneous; the relief valve is the paper's first-order model.
- Constant oil properties (no temperature, no air release); lumped line volumes, no pressure waves.
- The load resists: no overrunning load, so the cycle has no lowering and no braking energy to recover.
- The motor's inertia is the paper's test-stand value, so a load step shows as a speed spike no supply can
  prevent; a machine's own inertia would smooth those and also average a digital pump's flow steps.
- Ideal, noise-free measurements of speed and both pressures; the controllers use the nominal model data.
- Peaks are read at the 10 ms communication points, so a pressure peak between two points is missed.
- The requirements judged in Q1 and Q3 are assumptions of this study, not the paper's.
- Q5 of the paper (reliability, safety, ecology) is not answered: the model has none of it, beyond the
  energy saved.
"""


def write(path, M, sweep, figures, context):
    """Write the Markdown report to `path`.  `M`: {strategy: metrics} of the
    main runs; `sweep`: the sweep's metrics; `figures`: {key: file name};
    `context`: what was run (cycle, command, times)."""
    cyc = context["cycle"]
    failed = [m for m in sweep if "error" in m]
    out = [
        "# Efficiency study: \"digital\" against traditional hydrostatic transmission",
        "",
        f"Generated by `{context['command']}` in {context['wall']:.1f} s "
        f"({context['n_runs']} simulations: {len(M)} main runs and a sweep of {len(sweep)} on "
        f"{context['workers']}). FMUs: " + "; ".join(f"`{k}` {v}" for k, v in context["fmus"].items()) + ".",
        "",
        "The four supply strategies of the seed paper's question (Jan, Kędzia, Śliwiński), each a controller "
        "outside the FMU sampled every 10 ms (the communication step), drive the packaged FMUs through one duty "
        "cycle; every number below is computed from the FMUs' energy outputs and time series.",
        "",
        "## Duty cycle",
        "",
        f"`{cyc.name}`: {cyc.description}",
        "",
        cyc.table(),
        "",
        "## Strategies",
        "",
        "All four share one speed loop: flow demand = q_s × (speed demand + PI on the speed error) + leakage "
        "estimated from the measured pressures; they differ in how they realise it. The PI gains (kp = 0.05, "
        "ki = 4 /s, crossover near 0.6 Hz) are kept low because the flow-to-speed path has the lightly damped "
        "26 Hz mode of the line compliance against the motor; the controllers sample every 10 ms, some 150 "
        "samples per crossover period and four per period of that mode, and switching an on/off valve faster "
        "than its own 20 ms lag would buy nothing. Commands are held over each step; a stop demand "
        "(below 0.5 rad/s) asks for no flow and resets the integrator. See `study/controllers.py`.",
        "",
        "- **(a) digital pump, 50 Hz**: pump code 0..15 (bit i-1 = pump i, 2/4/8/16 cm3/rev) nearest the flow "
        "demand, changed only when the demand is 0.6 of a step away and at least 40 ms after the last change; "
        "distribution valve fully open.",
        "- **(b) digital pump + inverter**: the smallest code that can deliver the demand at 50 Hz, and the shaft "
        "speed (10..50 Hz, ramp 0→50 Hz in 0.5 s) that makes it deliver it exactly; while the ramp is under way "
        "the code nearest the demand at the present speed.",
        "- **(c) variable-displacement pump, 50 Hz** (HydrostaticTransmission.fmu): displacement command = flow "
        "demand / (w_p D_max), D_max = 30 cm3/rev, swash plate lag 50 ms.",
        "- **(d) full flow + valve throttling**: all four pumps at 50 Hz, the distribution valve's opening = flow "
        "demand / flow of the fully open valve at the measured pressure drop; the relief valve takes the rest.",
        "",
        "## Results over the cycle",
        "",
        "Energy (E_pump + E_makeup = E_load + losses + ΔE_stored; the defect is the worst over the run, "
        "relative to max(E_pump, 1 J)):",
        "",
        energy_table(M),
        "",
        "Speed tracking, pressures and switching (on/off valve toggles: pump valves changing state; reversals: "
        "direction changes of the continuous command by more than 1 % of its span):",
        "",
        dynamics_table(M),
        "",
    ]
    for key, title in (("speed", "Motor speed against the demand"), ("pressures", "Pressures"),
                       ("losses", "Cumulative energy by kind")):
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
        answer_q2(M, sweep),
        "",
        "### 3. Do the dynamic parameters meet the requirements?",
        "",
        answer_q3(M, sweep),
        "",
        "### 4. What savings result?",
        "",
        answer_q4(M, sweep),
        "",
        "## Sweep",
        "",
        f"{len(sweep)} runs on Dask ({context['workers']}), {context['sweep_wall']:.1f} s. "
        f"Load–speed grid: every strategy at constant loads and with the cycle's speed demand scaled "
        f"(same segments and times). Dynamics grid: the on/off valves' (or swash plate's) time constant and the "
        f"relief valve's.",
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
    out += ["## What the model leaves out", "", LIMITS]
    path.write_text("\n".join(out))
