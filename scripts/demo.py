"""The main job: simulate the paper's start-up through fmpy and report it.

    python scripts/demo.py FMU [--out DIR] [--stop-time S] [--pump-speed RAD_S] [--load N.m]

Writes DIR/startup.csv (SI units, one row per 1 ms communication point),
DIR/startup.png (pressures in bar, speed in rpm, relief flow in l/min,
efficiency) and prints a summary.
"""

import argparse
import math
import pathlib

import numpy as np
from fmpy import simulate_fmu

OUTPUTS = [
    "pump_pressure", "motor_pressure", "motor_speed", "relief_flow", "pump_flow",
    "valve_flow", "pump_torque", "motor_torque", "E_pump", "E_load", "E_relief",
    "E_valve", "E_leakage", "E_friction", "E_makeup", "E_stored", "efficiency",
]
RPM = 60 / (2 * math.pi)
BAR = 1e-5
LPM = 6e4


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("fmu")
    ap.add_argument("--out", default="out")
    ap.add_argument("--stop-time", type=float, default=2.0)
    # The paper's start-up: q_p w_p = 723e-6 m3/s with all four pumps (30 cm3/rev).
    ap.add_argument("--pump-speed", type=float, default=723e-6 / (30e-6 / (2 * math.pi)))
    ap.add_argument("--load", type=float, default=60.0)
    a = ap.parse_args()
    if not pathlib.Path(a.fmu).is_file():
        ap.error(f"no FMU at {a.fmu} (build it with `cargo xtask fmu`)")
    # Below these the summary's shares divide by a pump energy of 0.
    if not a.stop_time > 0.0:
        ap.error(f"--stop-time must be positive, not {a.stop_time:g}")
    if not a.pump_speed > 0.0:
        ap.error(f"--pump-speed must be positive, not {a.pump_speed:g}")

    out = pathlib.Path(a.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        ap.error(f"cannot write to --out {out}: {e}")
    res = simulate_fmu(
        a.fmu,
        stop_time=a.stop_time,
        output_interval=1e-3,
        start_values={"pump_speed": a.pump_speed, "load_torque": a.load},
        output=OUTPUTS,
    )
    t = res["time"]
    cols = ["time"] + OUTPUTS
    units = ["s", "Pa", "Pa", "rad/s", "m3/s", "m3/s", "m3/s", "N.m", "N.m"] + ["J"] * 8 + ["1"]
    csv = out / "startup.csv"
    np.savetxt(csv, np.column_stack([res[c] for c in cols]), delimiter=",",
               header=",".join(f"{c} [{u}]" for c, u in zip(cols, units)), comments="", fmt="%.10g")

    summary = summarize(res, a)
    (out / "summary.txt").write_text(summary + "\n")
    png = out / "startup.png"
    plot(res, png, a)
    print(summary)
    print(f"\nwrote {csv}, {png} and {out / 'summary.txt'}")


def summarize(res, a):
    t = res["time"]
    lines = [
        f"Digital hydrostatic transmission, start-up: all four pumps at {a.pump_speed * RPM:.1f} rpm "
        f"(q_p w_p = {a.pump_speed * 30e-6 / (2 * math.pi) * LPM:.2f} l/min), load {a.load:g} N.m, {t[-1]:g} s",
    ]
    for name, label in [("pump_pressure", "pump-line pressure p_p"), ("motor_pressure", "motor-line pressure p_s")]:
        k = int(np.argmax(res[name]))
        lines.append(f"  peak {label}: {res[name][k] * BAR:8.2f} bar at t = {t[k] * 1e3:6.1f} ms; "
                     f"final {res[name][-1] * BAR:.2f} bar")
    moving = np.nonzero(res["motor_speed"] > 0)[0]
    if len(moving):
        lines.append(f"  shaft breaks away at t = {t[moving[0]] * 1e3:.0f} ms (first communication point moving)")
    tail = t >= t[-1] - 0.2
    w = res["motor_speed"][tail]
    lines.append(f"  settled motor speed (last 0.2 s): {w.mean():.3f} rad/s = {w.mean() * RPM:.1f} rpm "
                 f"(spread {np.ptp(w) * RPM:.3f} rpm)")
    k = int(np.argmax(res["relief_flow"]))
    lines.append(f"  peak relief flow: {res['relief_flow'][k] * LPM:.2f} l/min at t = {t[k] * 1e3:.1f} ms")
    e = {n: res[n][-1] for n in OUTPUTS if n.startswith("E_")}
    stored = e["E_stored"] - res["E_stored"][0]
    lines.append(f"  energy from the pumps E_pump = {e['E_pump'] / 1e3:.3f} kJ, split:")
    for n, label in [("E_load", "useful work on the load"), ("E_relief", "relief valve"),
                     ("E_valve", "distribution valve throttling"), ("E_leakage", "leakage"),
                     ("E_friction", "motor viscous friction")]:
        lines.append(f"    {label:32s} {e[n] / 1e3:9.4f} kJ  {100 * e[n] / e['E_pump']:6.2f} %")
    lines.append(f"    {'stored (kinetic + compression)':32s} {stored / 1e3:9.4f} kJ  {100 * stored / e['E_pump']:6.2f} %")
    balance = e["E_pump"] + e["E_makeup"] - (e["E_load"] + e["E_relief"] + e["E_valve"] + e["E_leakage"]
                                              + e["E_friction"] + stored)
    lines.append(f"    energy balance defect: {balance:.3e} J ({balance / e['E_pump']:.1e} of E_pump)")
    lines.append(f"  overall efficiency E_load/E_pump: {100 * res['efficiency'][-1]:.2f} %")
    return "\n".join(lines)


def plot(res, png, a):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = res["time"]
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax[0].plot(t, res["pump_pressure"] * BAR, label="pump line p_p")
    ax[0].plot(t, res["motor_pressure"] * BAR, label="motor line p_s")
    ax[0].axhline(190, color="grey", ls=":", label="relief setting p_o")
    ax[0].set_ylabel("pressure [bar]")
    ax[1].plot(t, res["motor_speed"] * RPM, color="C2")
    ax[1].set_ylabel("motor speed [rpm]")
    ax[2].plot(t, res["relief_flow"] * LPM, color="C3", label="relief Q_z")
    ax[2].plot(t, res["pump_flow"] * LPM, color="C4", ls="--", label="pumps Q_p")
    ax[2].set_ylabel("flow [l/min]")
    ax[3].plot(t, 100 * res["efficiency"], color="C5")
    ax[3].set_ylabel("efficiency [%]")
    ax[3].set_xlabel("time [s]")
    for x in ax:
        x.grid(alpha=0.3)
    ax[0].legend(loc="upper right")
    ax[2].legend(loc="upper right")
    fig.suptitle(f"Digital hydrostatic transmission: start-up, all pumps at {a.pump_speed * RPM:.0f} rpm, "
                 f"load {a.load:g} N.m")
    fig.tight_layout()
    fig.savefig(png, dpi=110)


if __name__ == "__main__":
    main()
