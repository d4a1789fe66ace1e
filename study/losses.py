"""The loss models the study turns on, the ranges of their coefficients for
the Monte Carlo, and the few loss formulas the open-centre baseline (e) has
to evaluate outside the FMU.

Loss models (docs/model.md §9): every run of the study has the pumps', the
hydraulic motor's and the electric drive's losses on (`pump_losses`,
`motor_losses`, `drive_losses`), and the relief valve's opening lag
(`relief_opening_lag`, §6.3), so that a relief valve below its opening
pressure closes instead of discharging (the artefact of eq. 5 the issue
names).  Strategy (b) and the paper's open-loop run ("p") add `inverter`;
for (e) the runner computes the pumps' friction, the bypass and the electric
motor itself (`runner.open_centre`), so the FMU has `pump_losses` and
`drive_losses` off there.  `losses=False` in a `runner.Case`
gives the paper's model instead (used for the paper's 20 dm3/min case
without losses and to check the runner against the reference traces).

The Monte Carlo draws every coefficient independently and uniformly from
its range (`RANGES`).  A range is the published one where docs/model.md §9
gives one (viscosity grade, gear pump efficiency, unloading valve pressure
drop, IE class of the motor); elsewhere it is a stated +-fraction of the
default, which the table marks "assumed".  Every value stays within the
parameter's declared min/max (modelDescription/variables.toml), which
`check` verifies against the FMU's model description.  One sample is applied
to all strategies (common random numbers), so the differences between
strategies carry only the uncertainty that does not cancel.
"""

import math
from dataclasses import dataclass

import numpy as np

# The loss models, on in every run of the study (the FMUs' defaults are off).
ON = {"pump_losses": True, "motor_losses": True, "drive_losses": True, "relief_opening_lag": True}

# The gear pumps' published hydro-mechanical efficiency, 80..93 %
# (docs/model.md §9.2), over the pressures they work at here (50..190 bar) at
# 1475 rpm: the Monte Carlo scales their three friction coefficients by one
# factor k, drawn from the range of k over which the pump's efficiency stays
# within that band at both ends of the pressure range (at k = 1, the
# defaults, it is 84 % at 50 bar and 92 % at 190 bar).
GEAR_EFFICIENCY_BAND = (0.80, 0.93)
GEAR_PRESSURES = (50e5, 190e5)
GEAR_REF_SPEED = 1475 * 2 * math.pi / 60
GEAR_FRICTION = ("gear_pump_coulomb", "gear_pump_viscous", "gear_pump_drag_pressure")

# The open-centre baseline's pressure margin over the load (Pa): what its
# bypass (pressure-compensating) valve holds across the metering valve.
BYPASS_MARGIN = 10e5


@dataclass(frozen=True)
class Range:
    """A coefficient's Monte Carlo range: absolute (lo, hi), relative
    (+-`rel` around the FMU's default), or `factors` (lo, hi) times the
    default."""

    name: str
    lo: float = None
    hi: float = None
    rel: float = None
    source: str = ""
    factors: tuple = None

    def bounds(self, nominal, md_vars=None):
        if self.name == "gear_pump_friction_scale":
            return gear_scale_bounds(md_vars)
        if self.rel is not None:
            return nominal * (1 - self.rel), nominal * (1 + self.rel)
        if self.factors is not None:
            return nominal * self.factors[0], nominal * self.factors[1]
        return self.lo, self.hi


RANGES = (
    Range("oil_viscosity", 0.032, 0.051,
          source="VG 46 at the paper's 40 ± 5 °C: 37-58 mm2/s by a Walther fit of its 46 and 6.8 mm2/s at 40 and "
                 "100 °C (ISO 3448), 870 kg/m3"),
    Range("gear_pump_friction_scale",
          source="one factor on the gear pumps' three friction coefficients, over the range that keeps their "
                 "hydro-mechanical efficiency within the published 80-93 % of external gear pumps (Michael, "
                 "Khalid, Wanke, SAE 2012-01-2041; docs/model.md §9.2) at 50 and at 190 bar, 1475 rpm, at the "
                 "nominal viscosity (with the viscosity drawn as well, about 77 to 94 %)"),
    Range("gear_pump_slip", rel=0.3, source="assumed ±30 % (docs/model.md §9.2 gives no range)"),
    Range("unloading_valve_pressure_drop", 3e5, 8e5,
          source="poppet valves of this size drop 3-8 bar at rated flow (docs/model.md §9.3)"),
    Range("piston_pump_slip", factors=(0.3, 1.3),
          source="assumed 0.3 to 1.3 times the default: a volumetric efficiency of 98 to 91 % at 190 bar and full "
                 "stroke (93 % at the default), around the 95-97 % axial piston pumps reach"),
    Range("piston_pump_coulomb_fixed", rel=0.3, source="assumed ±30 %"),
    Range("piston_pump_coulomb_stroke", rel=0.3, source="assumed ±30 %"),
    Range("piston_pump_viscous", rel=0.3, source="assumed ±30 %"),
    Range("piston_pump_drag_pressure", rel=0.3, source="assumed ±30 %"),
    Range("motor_slip", rel=0.3, source="assumed ±30 %"),
    Range("motor_viscous", rel=0.3, source="assumed ±30 %"),
    Range("motor_coulomb", rel=0.3, source="assumed ±30 %"),
    Range("motor_drag_pressure", rel=0.3, source="assumed ±30 %"),
    Range("emotor_rated_efficiency", 0.901, 0.933,
          source="IE3 91.4 % less the IEC 60034-1 tolerance (-15 % of the losses) up to the IE4 value "
                 "93.3 % (IEC 60034-30-1, 11 kW, 4 poles, 50 Hz)"),
    Range("emotor_stator_copper_share", rel=0.2, source="assumed ±20 % (shares rescaled to add up to at most 1)"),
    Range("emotor_rotor_copper_share", rel=0.2, source="assumed ±20 %"),
    Range("emotor_iron_share", rel=0.2, source="assumed ±20 %"),
    Range("emotor_friction_share", rel=0.2, source="assumed ±20 %"),
    Range("emotor_magnetizing_current", 0.3, 0.5,
          source="assumed: no-load current 30-50 % of rated for 11 kW 4-pole motors"),
    Range("inverter_efficiency", 0.965, 0.985, source="assumed ±1 point around 97.5 %"),
    Range("inverter_fixed_loss_share", rel=0.3, source="assumed ±30 %"),
    Range("inverter_linear_loss_share", rel=0.3, source="assumed ±30 %"),
    Range("bypass_margin", 5e5, 15e5,
          source="assumed: the open-centre baseline's pressure margin, 5-15 bar (study parameter, not the FMU's)"),
)
# Not FMU parameters: the runner takes them out of a case's parameters (the
# gear pumps' efficiency stays in a draw for the sensitivity analysis).
STUDY_PARAMETERS = {"bypass_margin": BYPASS_MARGIN, "gear_pump_friction_scale": 1.0}
SHARES = ("emotor_stator_copper_share", "emotor_rotor_copper_share", "emotor_iron_share", "emotor_friction_share")


def defaults(md_vars):
    """Nominal value of every coefficient of `RANGES`: the FMU's start values
    (`md_vars`: name -> model variable, both FMUs' merged) and the study's
    own."""
    nominal = {}
    for r in RANGES:
        if r.name in md_vars:
            nominal[r.name] = float(md_vars[r.name].start)
        else:
            nominal[r.name] = STUDY_PARAMETERS[r.name]
    return nominal


def gear_hm_efficiency(p, mu, pressure, speed=GEAR_REF_SPEED, scale=1.0):
    """Hydro-mechanical efficiency of a delivering gear pump (docs/model.md
    §9.2) with its friction coefficients `p` times `scale`: ideal torque q p
    over q (p + C_f p + C_v mu w + p_c)."""
    loss = p["gear_pump_coulomb"] * pressure + p["gear_pump_viscous"] * mu * speed + p["gear_pump_drag_pressure"]
    return pressure / (pressure + scale * loss)


def gear_scale_bounds(md_vars):
    """The friction scale k's range: the efficiency at the highest pressure
    no better than the band's top, at the lowest no worse than its bottom
    (nominal coefficients and viscosity)."""
    nominal = {k: float(md_vars[k].start) for k in GEAR_FRICTION}
    mu = float(md_vars["oil_viscosity"].start)
    lo_eta, hi_eta = GEAR_EFFICIENCY_BAND
    p_lo, p_hi = GEAR_PRESSURES
    # eta = 1 / (1 + k L / p) => k = (1/eta - 1) p / L
    loss = lambda p: (1 / gear_hm_efficiency(nominal, mu, p) - 1)  # k = 1
    return (1 / hi_eta - 1) / loss(p_hi), (1 / lo_eta - 1) / loss(p_lo)


def to_parameters(draw, md_vars):
    """FMU parameters (and study parameters) of one draw of `RANGES`: the
    gear pumps' friction scale multiplies their three friction
    coefficients; the motor's loss shares are scaled down together if they
    would add up to more than 1."""
    out = dict(draw)
    if "gear_pump_friction_scale" in draw:
        k = draw["gear_pump_friction_scale"]
        out.update({name: float(md_vars[name].start) * k for name in GEAR_FRICTION})
    total = sum(out.get(k, 0.0) for k in SHARES)
    if total > 1.0:
        # A hair under 1: shares divided by their sum can add up to
        # 1 + 2e-16 in floating point, which the FMU refuses.
        scale = (1.0 - 1e-12) / total
        out.update({k: out[k] * scale for k in SHARES if k in out})
    return out


def sample(n, md_vars, seed=0):
    """`n` independent draws (list of dicts of FMU and study parameters)."""
    rng = np.random.default_rng(seed)
    nominal = defaults(md_vars)
    draws = []
    for _ in range(n):
        d = {}
        for r in RANGES:
            lo, hi = r.bounds(nominal[r.name], md_vars)
            d[r.name] = float(rng.uniform(lo, hi))
        params = to_parameters(d, md_vars)
        bad = check(params, md_vars)
        if bad:
            raise ValueError(f"a draw leaves the declared range: {bad}")
        draws.append(params)
    return draws


# HP 46 about 10 K above the paper's 40 °C, as oil warms over a shift: a
# viscosity outside the Monte Carlo's 32-51 mPa.s, so run as an alternative
WARM_VISCOSITY = 0.026  # Pa.s
WARM_OIL = "warm oil: 26 mPa.s instead of 40 (HP 46 about 10 K above the paper's 40 °C)"


def alternatives(md_vars):
    """Assumptions the Monte Carlo cannot span, each as (label, {strategy:
    FMU parameters}). A draw moves every coefficient around its own
    default, independently, so how one unit's default relates to another's
    stays as the defaults set it; and no source in docs/model.md §9 fixes
    how much the gear pumps churn against the piston pump, or how much
    either slips beyond the ranges drawn; nor can it reach an oil warmer than the sampled viscosity
range. Each alternative is run alone (study.alternative_runs)."""
    d = lambda name: float(md_vars[name].start)  # noqa: E731
    digital = ("a", "b")
    return [
        ("the piston pump churns as much as the gear pumps (C_v,a = C_v,g)",
         {"c": {"piston_pump_viscous": d("gear_pump_viscous")}}),
        ("the gear pumps churn as little as the piston pump (C_v,g = C_v,a)",
         {s: {"gear_pump_viscous": d("piston_pump_viscous")} for s in digital}),
        # (half lies inside the Monte Carlo's 0.3 to 1.3 times the default)
        ("the piston pump slips a quarter as much (about 98 % volumetric efficiency at 190 bar)",
         {"c": {"piston_pump_slip": d("piston_pump_slip") / 4}}),
        ("the gear pumps slip half as much", {s: {"gear_pump_slip": d("gear_pump_slip") / 2} for s in digital}),
        (WARM_OIL, {s: {"oil_viscosity": WARM_VISCOSITY} for s in digital + ("c",)}),
    ]


def nominal_parameters(md_vars):
    return to_parameters(defaults(md_vars), md_vars)


def check(values, md_vars):
    """The names and values of `values` that leave their declared min/max."""
    bad = []
    for k, v in values.items():
        var = md_vars.get(k)
        if var is None:
            continue
        lo = -math.inf if var.min is None else float(var.min)
        hi = math.inf if var.max is None else float(var.max)
        if not lo <= v <= hi:
            bad.append((k, v, lo, hi))
    return bad


def ranges_table(md_vars):
    nominal = defaults(md_vars)
    rows = ["| coefficient | nominal | Monte Carlo range | source |", "|---|---:|---:|---|"]
    for r in RANGES:
        lo, hi = r.bounds(nominal[r.name], md_vars)
        rows.append(f"| `{r.name}` | {nominal[r.name]:.4g} | {lo:.4g} – {hi:.4g} | {r.source} |")
    return "\n".join(rows)


# --- what the open-centre baseline (e) evaluates outside the FMU ----------

def gear_friction_torque(p, mu, displacement, pressure, speed):
    """Torque of delivering gear pumps of total displacement `displacement`
    beyond the ideal one (docs/model.md §9.2), at `pressure` (array)."""
    return displacement * (p["gear_pump_coulomb"] * np.abs(pressure) + p["gear_pump_viscous"] * mu * speed
                           + p["gear_pump_drag_pressure"])


def emotor_loss(p, speed, torque):
    """The induction motor's loss, W (docs/model.md §9.6), direct on line,
    held at the map's edge outside 0.1 <= n <= 1.2, 0 <= tau <= 1.5 (as the
    FMU clamps it)."""
    pn, wn, eta = p["emotor_rated_power"], p["emotor_rated_speed"], p["emotor_rated_efficiency"]
    p_ln = pn * (1 / eta - 1)
    n = np.clip(np.asarray(speed, float) / wn, 0.1, 1.2)
    tau = np.clip(np.abs(np.asarray(torque, float)) / (pn / wn), 0.0, 1.5)
    kcs, kcr, kfe, kfw = (p[k] for k in SHARES)
    kll = 1 - kcs - kcr - kfe - kfw
    i0 = p["emotor_magnetizing_current"]
    lsh = kcs * (i0 ** 2 + (1 - i0 ** 2) * tau ** 2) + kcr * tau ** 2 + kfe * n ** 1.5 + kfw * n ** 2 + kll * tau ** 2
    return p_ln * lsh
