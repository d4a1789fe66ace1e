"""modelDescription.xml of the four FMUs against their interface
contracts: docs/model.md (the physics contract, version 2) for the digital
one, docs/HydrostaticTransmission.md for the traditional one,
docs/Drivetrain.md and docs/DriveController.md for the other two; and each
FMU's documentation page against the docs/ pages it is rendered from."""

import html.parser
import math
import re
import tomllib
import zipfile

import pytest
from fmpy.validation import validate_fmu

import harness

HST = "HydrostaticTransmission"
DRIVETRAIN = harness.DRIVETRAIN
CONTROLLER = harness.CONTROLLER

# The physics contract's interface tables (version 2, restated in
# docs/model.md §14), written out here
# independently of variables.toml.
INPUTS = {
    "pump1_on": ("Boolean", "discrete", None, True),
    "pump2_on": ("Boolean", "discrete", None, True),
    "pump3_on": ("Boolean", "discrete", None, True),
    "pump4_on": ("Boolean", "discrete", None, True),
    "pump_speed": ("Real", "continuous", "rad/s", 1475 * 2 * math.pi / 60),
    "valve_opening": ("Real", "continuous", "1", 1.0),
    "load_torque": ("Real", "continuous", "N.m", 60.0),
    "external_torque": ("Real", "continuous", "N.m", 0.0),
}
OUTPUTS = {
    "pump_pressure": "Pa", "motor_pressure": "Pa", "motor_speed": "rad/s",
    "relief_flow": "m3/s", "pump_flow": "m3/s", "valve_flow": "m3/s",
    "pump_torque": "N.m", "motor_torque": "N.m", "E_pump": "J", "E_load": "J",
    "E_relief": "J", "E_valve": "J", "E_leakage": "J", "E_friction": "J",
    "E_stored": "J", "efficiency": "1", "E_shaft": "J", "E_makeup": "J",
    "pump_pressure_peak": "Pa", "motor_pressure_peak": "Pa",
}
CM3_PER_REV = 1e-6 / (2 * math.pi)
PARAMETERS = {
    "pump1_displacement": (2 * CM3_PER_REV, "m3/rad"),
    "pump2_displacement": (4 * CM3_PER_REV, "m3/rad"),
    "pump3_displacement": (8 * CM3_PER_REV, "m3/rad"),
    "pump4_displacement": (16 * CM3_PER_REV, "m3/rad"),
    "motor_displacement": (4.76e-6, "m3/rad"),
    "motor_inertia": (5.4e-3, "kg.m2"),
    "motor_viscous_friction": (0.03, "N.m.s/rad"),
    "bulk_modulus": (1.5e9, "Pa"),
    "pump_line_volume": (150e-6, "m3"),
    "motor_line_volume": (230e-6, "m3"),
    "pump_leakage": (5.4e-12, "m3/(s.Pa)"),
    "motor_leakage": (5.4e-12, "m3/(s.Pa)"),
    "valve_conductance": (7.23e-7, "m3/(s.Pa0.5)"),
    "relief_pressure": (19e6, "Pa"),
    "relief_gain": (0.52e-9, "m3/(s.Pa)"),
    "relief_time_constant": (0.2, "s"),
    "relief_inertial": (True, None),
    "switching_time_constant": (0.02, "s"),
    "laminar_pressure": (1e4, "Pa"),
    "makeup_conductance": (1e-5, "m3/(s.Pa0.5)"),
    "relief_opening_lag": (False, None),
    "relief_closing_time_constant": (0.0, "s"),
}

# docs/HydrostaticTransmission.md: the same, but for the pump.
DIGITAL_ONLY = {f"pump{i}_on" for i in range(1, 5)} | {f"pump{i}_displacement" for i in range(1, 5)} | {
    "switching_time_constant"}
# The loss models' coefficients of each pump (docs/model.md 9.2-9.4).
GEAR_PUMP_LOSSES = {"gear_pump_slip", "gear_pump_coulomb", "gear_pump_viscous", "gear_pump_drag_pressure",
                    "unloading_valve_pressure_drop", "unloading_valve_rated_flow"}
PISTON_PUMP_LOSSES = {"piston_pump_slip", "piston_pump_coulomb_fixed", "piston_pump_coulomb_stroke",
                      "piston_pump_viscous", "piston_pump_drag_pressure"}
HST_INPUTS = {k: v for k, v in INPUTS.items() if k not in DIGITAL_ONLY}
HST_INPUTS["displacement_command"] = ("Real", "continuous", "1", 1.0)
HST_PARAMETERS = {k: v for k, v in PARAMETERS.items() if k not in DIGITAL_ONLY}
HST_PARAMETERS.update({
    "max_displacement": (30 * CM3_PER_REV, "m3/rad"),
    "displacement_time_constant": (0.05, "s"),
    "pump_leakage": (2.7e-12, "m3/(s.Pa)"),
})

# docs/Drivetrain.md's tables ("Parameters (defaults)", "Inputs and outputs").
DRIVETRAIN_INPUTS = {
    "motor_speed": ("Real", "continuous", "rad/s", 0.0),
    "road_grade": ("Real", "continuous", "1", 0.0),
    "brake_command": ("Real", "continuous", "1", 0.0),
}
DRIVETRAIN_PARAMETERS = {
    "shaft_stiffness": (400.0, "N.m/rad"),
    "shaft_damping": (2.0, "N.m.s/rad"),
    "gear_ratio": (25.0, "1"),
    "gear_efficiency": (0.95, "1"),
    "wheel_radius": (0.3, "m"),
    "vehicle_mass": (2500.0, "kg"),
    "wheel_inertia": (2.0, "kg.m2"),
    "rolling_resistance": (0.02, "1"),
    "brake_torque_max": (3000.0, "N.m"),
    "initial_vehicle_speed": (0.0, "m/s"),
}
DRIVETRAIN_OUTPUTS = {
    "torque_on_motor": "N.m", "shaft_torque": "N.m", "vehicle_speed": "m/s", "wheel_speed": "rad/s",
    "gearbox_input_speed": "rad/s", "shaft_twist": "rad", "distance": "m", "E_in": "J", "E_damper": "J",
    "E_gear": "J", "E_rolling": "J", "E_brake": "J", "E_grade": "J", "E_stored": "J",
}
# docs/DriveController.md: the scenario's table and the speed controller.
CONTROLLER_INPUTS = {"vehicle_speed": ("Real", "continuous", "m/s", 0.0)}
CONTROLLER_PARAMETERS = {
    "sample_period": (0.01, "s"),
    "t_drive_off": (1.0, "s"),
    "cruise_speed": (1.2, "m/s"),
    "ramp_time": (3.0, "s"),
    "t_climb": (8.0, "s"),
    "climb_grade": (0.12, "1"),
    "grade_ramp_time": (4.0, "s"),
    "t_crest": (18.0, "s"),
    "descent_grade": (-0.12, "1"),
    "t_stop": (28.0, "s"),
    "t_restart": (36.0, "s"),
    "pump_speed_nominal": (1475 * 2 * math.pi / 60, "rad/s"),
    "smallest_displacement": (2 * CM3_PER_REV, "m3/rad"),
    "motor_displacement": (4.76e-6, "m3/rad"),
    "gear_ratio": (25.0, "1"),
    "wheel_radius": (0.3, "m"),
    "volumetric_efficiency_estimate": (0.85, "1"),
    "speed_gain": (2.0, "1"),
    "speed_integral_gain": (4.0, "1/s"),
    "stop_speed": (0.05, "m/s"),
    "brake_release_delay": (0.3, "s"),
    "brake_margin": (0.1, "m/s"),
    "brake_gain": (2.0, "s/m"),
}
# Real outputs (unit) and the discrete ones (type).
CONTROLLER_OUTPUTS = {"brake_command": "1", "road_grade": "1", "speed_setpoint": "m/s", "flow_demand": "m3/s"}
CONTROLLER_DISCRETE_OUTPUTS = {"pump1_on": "Boolean", "pump2_on": "Boolean", "pump3_on": "Boolean",
                               "pump4_on": "Boolean", "pump_code": "Integer", "drive_phase": "Integer"}

EXPECTED = {
    harness.DIGITAL: (INPUTS, PARAMETERS),
    HST: (HST_INPUTS, HST_PARAMETERS),
    DRIVETRAIN: (DRIVETRAIN_INPUTS, DRIVETRAIN_PARAMETERS),
    CONTROLLER: (CONTROLLER_INPUTS, CONTROLLER_PARAMETERS),
}
OUTPUT_TABLES = {harness.DIGITAL: OUTPUTS, HST: OUTPUTS, DRIVETRAIN: DRIVETRAIN_OUTPUTS,
                 CONTROLLER: CONTROLLER_OUTPUTS}
CASES = [(m, kind, name) for m, (i, p) in EXPECTED.items()
         for kind, table in (("input", i), ("parameter", p)) for name in table]
# The default experiments (startTime, stopTime, tolerance, stepSize); the
# controller has no integrator, so no tolerance.
DEFAULT_EXPERIMENTS = {harness.DIGITAL: (0.0, 2.0, 1e-6, 1e-3), HST: (0.0, 2.0, 1e-6, 1e-3),
                       DRIVETRAIN: (0.0, 10.0, 1e-6, 1e-3), CONTROLLER: (0.0, 42.0, None, 1e-2)}


def md_of(model):
    return harness.model_description(model.fmu)


def vars_of(model):
    return {v.name: v for v in md_of(model).modelVariables}


def test_fmpy_validate_finds_no_problem(model):
    assert validate_fmu(str(model.fmu)) == []


class _Headings(html.parser.HTMLParser):
    """The (level, text) of every <h1>..<h6> of an HTML page, in order,
    and the text of its <pre> blocks."""

    def __init__(self):
        super().__init__()
        self.headings, self.pre, self._in, self._text = [], [], None, []

    def handle_starttag(self, tag, attrs):
        if re.fullmatch(r"h[1-6]", tag) or tag == "pre":
            self._in, self._text = tag, []

    def handle_endtag(self, tag):
        if tag == self._in:
            text = " ".join("".join(self._text).split())
            if tag == "pre":
                self.pre.append("".join(self._text))
            else:
                self.headings.append((int(tag[1]), text))
            self._in = None

    def handle_data(self, data):
        if self._in:
            self._text.append(data)


def markdown_headings(text):
    """The (level, text) of a Markdown page's ATX headings (not those in
    fenced code), with the inline markup (code, emphasis, links) dropped."""
    out, fence = [], None
    for line in text.splitlines():
        m = re.match(r"\s{0,3}(`{3,}|~{3,})", line)
        if m:
            if fence is None:
                fence = m.group(1)[0]
            elif m.group(1)[0] == fence:
                fence = None
            continue
        if fence:
            continue
        m = re.match(r" {0,3}(#{1,6})\s+(.*?)(?:\s+#+)?\s*$", line)
        if m:
            t = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", m.group(2))
            t = t.replace("`", "").replace("**", "").replace("__", "")
            out.append((len(m.group(1)), " ".join(t.split())))
    return out


def documentation_pages(model):
    """The Markdown pages the FMU's documentation/index.html is rendered
    from: its [[model]] entry's `docs` (modelDescription/variables.toml),
    then docs/fmu.md."""
    table = tomllib.loads((harness.ROOT / "modelDescription" / "variables.toml").read_text())
    entry = next(m for m in table["model"] if m["model_identifier"] == model.id)
    return [harness.ROOT / p for p in entry["docs"]] + [harness.ROOT / "docs" / "fmu.md"]


def test_archive_layout(model):
    with zipfile.ZipFile(model.fmu) as z:
        names = set(z.namelist())
        assert {"modelDescription.xml", f"binaries/linux64/{model.id}.so",
                "documentation/index.html"} <= names
        doc = z.read("documentation/index.html").decode()
    for v in vars_of(model):
        assert f"<code>{v}</code>" in doc, f"{v} is not documented"
    assert "from fmpy import" in doc and f"<h1>{model.id}</h1>" in doc
    page = _Headings()
    page.feed(doc)
    # The variables, every one in its table, and the example, which runs
    # this FMU.
    assert (2, "Variables") in page.headings
    assert any(h[1].startswith("Example") for h in page.headings)
    assert any("from fmpy import" in p and f"{model.id}.fmu" in p for p in page.pre)


def test_the_documentation_page_has_every_heading_of_its_docs_pages(model):
    """A consistency test between docs/ and the FMU's page: each page's
    headings appear in it at their levels and in their order (a page edited
    since the FMU was packaged fails here until `cargo xtask fmu`)."""
    with zipfile.ZipFile(model.fmu) as z:
        doc = z.read("documentation/index.html").decode()
    page = _Headings()
    page.feed(doc)
    at = 0
    for path in documentation_pages(model):
        headings = markdown_headings(path.read_text())
        assert headings, f"{path} has no headings"
        for h in headings:
            assert h in page.headings[at:], (
                f"{path.relative_to(harness.ROOT)}: heading {h} is not in {model.id}'s documentation/index.html "
                f"(after heading {at}: {page.headings[at:at + 3]} ...)")
            at = page.headings.index(h, at) + 1


def test_the_documentation_page_has_no_broken_code_span(model):
    """A backtick left in the rendered text is Markdown that did not render
    as written: a code span cut by a table's cell separator or by a wrapped
    line that starts like a list item."""
    with zipfile.ZipFile(model.fmu) as z:
        doc = z.read("documentation/index.html").decode()
    text = re.sub(r"<pre>.*?</pre>|<code>.*?</code>", "", doc, flags=re.S)
    text = re.sub(r"<style>.*?</style>|<script>.*?</script>", "", text, flags=re.S)
    stray = [text[max(0, i - 60):i + 20] for i in (m.start() for m in re.finditer("`", text))]
    assert not stray, f"{model.id}: stray backticks in documentation/index.html: {stray[:3]}"


def test_markdown_headings_are_read_as_the_page_renders_them():
    text = ("# The model: a `Drivetrain.fmu`\n\n```\n# not a heading\n```\n## 7. Make-up **(completion)** ##\n"
            "### [link](x.md) text\n    # indented code\n")
    assert markdown_headings(text) == [(1, "The model: a Drivetrain.fmu"), (2, "7. Make-up (completion)"),
                                       (3, "link text")]
    page = _Headings()
    page.feed('<h1>The model: a <code>Drivetrain.fmu</code></h1><h2>7. Make-up <strong>(completion)</strong></h2>'
              '<h3>&quot;digital&quot; &amp; more</h3><pre>from fmpy import x</pre>')
    assert page.headings == [(1, "The model: a Drivetrain.fmu"), (2, "7. Make-up (completion)"),
                             (3, '"digital" & more')]
    assert page.pre == ["from fmpy import x"]


def test_the_two_fmus_share_value_references_and_differ_in_the_pump():
    d = vars_of(harness.MODELS[harness.DIGITAL])
    h = vars_of(harness.MODELS[HST])
    assert md_of(harness.MODELS[harness.DIGITAL]).guid != md_of(harness.MODELS[HST]).guid
    shared = set(d) & set(h)
    assert set(d) - shared == DIGITAL_ONLY | GEAR_PUMP_LOSSES
    # The swash plate's lag is a continuous state in Model Exchange (its
    # command is continuous), hence its position and derivative.
    assert set(h) - shared == {"displacement_command", "max_displacement", "displacement_time_constant",
                               "displacement", "der(displacement)"} | PISTON_PUMP_LOSSES
    for name in shared:
        assert d[name].valueReference == h[name].valueReference, name
        assert d[name].unit == h[name].unit, name
    # The traditional FMU's own words where the pump differs: none of its
    # variables describes the gear pumps' delivering, friction or idling
    # (pump_shaft_torque, E_pump_friction and three derivatives did).
    for name, v in h.items():
        text = v.description or ""
        for gear in ("delivering pumps", "the pumps' friction", "idling pumps' torque", "idling pumps take, w_p"):
            assert gear not in text, (name, text)


def test_co_simulation_capabilities(model):
    MD = md_of(model)
    cs = MD.coSimulation
    assert cs.modelIdentifier == model.id
    assert cs.canHandleVariableCommunicationStepSize
    assert not cs.canBeInstantiatedOnlyOncePerProcess
    assert MD.fmiVersion == "2.0"
    de = MD.defaultExperiment
    assert tuple(None if x is None else float(x)
                 for x in (de.startTime, de.stopTime, de.tolerance, de.stepSize)) == \
        DEFAULT_EXPERIMENTS[model.id]
    assert (MD.modelExchange is not None) == model.model_exchange
    if MD.modelExchange is not None:
        assert MD.modelExchange.modelIdentifier == model.id
        assert MD.modelExchange.providesDirectionalDerivative
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert bool(cs.providesDirectionalDerivative) == model.solver


@pytest.mark.parametrize("ident,name", [(m, n) for m, k, n in CASES if k == "input"])
def test_inputs(ident, name):
    typ, variability, unit, start = EXPECTED[ident][0][name]
    v = vars_of(harness.MODELS[ident])[name]
    assert (v.causality, v.type, v.variability) == ("input", typ, variability)
    if typ == "Real":
        assert v.unit == unit
        assert float(v.start) == pytest.approx(start, rel=1e-9)
    else:
        assert v.start in (True, "true")
    assert v.description


def test_input_bounds(model):
    VARS = vars_of(model)
    if model.kind == "drivetrain":
        assert (float(VARS["road_grade"].min), float(VARS["road_grade"].max)) == (-1.0, 1.0)
        assert (float(VARS["brake_command"].min), float(VARS["brake_command"].max)) == (0.0, 1.0)
        # A motor turns either way; no bound.
        assert VARS["motor_speed"].min is None and VARS["motor_speed"].max is None
        assert VARS["motor_speed"].displayUnit == "rpm"
        return
    if model.kind == "controller":
        v = VARS["vehicle_speed"]
        assert v.min is None and v.max is None and v.displayUnit == "km/h"
        return
    if model.id == HST:
        c = VARS["displacement_command"]
        assert (float(c.min), float(c.max)) == (0.0, 1.0)
    assert float(VARS["pump_speed"].min) == 0.0
    assert float(VARS["load_torque"].min) == 0.0
    assert (float(VARS["valve_opening"].min), float(VARS["valve_opening"].max)) == (0.0, 1.0)
    assert VARS["pump_speed"].displayUnit == "rpm"


@pytest.mark.parametrize("ident,name", [(m, n) for m, table in OUTPUT_TABLES.items() for n in table])
def test_outputs(ident, name):
    v = vars_of(harness.MODELS[ident])[name]
    # the controller's outputs hold between its samples
    held = "discrete" if ident == CONTROLLER else "continuous"
    assert (v.causality, v.type, v.variability) == ("output", "Real", held)
    assert v.unit == OUTPUT_TABLES[ident][name]
    assert v.description


@pytest.mark.parametrize("ident", [harness.DIGITAL, HST])
def test_a_peak_declares_the_nominal_of_its_pressure(ident):
    """A peak is its pressure's running maximum (up to 4.9e7 Pa in the
    references): without a nominal of its own an importer would take 1."""
    v = vars_of(harness.MODELS[ident])
    for p in ("pump_pressure", "motor_pressure"):
        assert float(v[p + "_peak"].nominal) == float(v[p].nominal) == 1e7


@pytest.mark.parametrize("name", CONTROLLER_DISCRETE_OUTPUTS)
def test_the_controllers_discrete_outputs(name):
    v = vars_of(harness.MODELS[CONTROLLER])[name]
    assert (v.causality, v.type, v.variability) == ("output", CONTROLLER_DISCRETE_OUTPUTS[name], "discrete")
    assert v.description


@pytest.mark.parametrize("ident", [DRIVETRAIN, CONTROLLER])
def test_no_output_beyond_the_documented_ones(ident):
    """The drivetrain's and the controller's outputs are all in their
    pages' lists (but the solver's counters)."""
    listed = set(OUTPUT_TABLES[ident]) | (set(CONTROLLER_DISCRETE_OUTPUTS) if ident == CONTROLLER else set())
    outs = {n for n, v in vars_of(harness.MODELS[ident]).items() if v.causality == "output"}
    counters = {"solver_steps", "solver_rhs_evaluations", "solver_jacobian_evaluations", "solver_events"}
    assert outs - counters == listed
    assert outs & counters == (counters if ident == DRIVETRAIN else set())


@pytest.mark.parametrize("ident,name", [(m, n) for m, k, n in CASES if k == "parameter"])
def test_parameters(ident, name):
    start, unit = EXPECTED[ident][1][name]
    v = vars_of(harness.MODELS[ident])[name]
    assert v.causality == "parameter" and v.variability in ("fixed", "tunable")
    if unit is None:
        assert v.type == "Boolean" and v.start in ((True, "true") if start else (False, "false"))
    else:
        assert v.unit == unit
        assert float(v.start) == pytest.approx(start, rel=1e-12)
    assert v.description


# SI base-unit exponents (kg, m, s, rad) of the units the four FMUs use,
# written out here from their names.
BASE_UNITS = {
    "Pa": (1, -1, -2, 0), "rad/s": (0, 0, -1, 1), "m3/s": (0, 3, -1, 0), "m3/rad": (0, 3, 0, -1),
    "m3": (0, 3, 0, 0), "N.m": (1, 2, -2, 0), "kg.m2": (1, 2, 0, 0), "N.m.s/rad": (1, 2, -1, -1),
    "m3/(s.Pa)": (-1, 4, 1, 0), "s": (0, 0, 1, 0), "J": (1, 2, -2, 0), "Pa/s": (1, -1, -3, 0),
    "rad/s2": (0, 0, -2, 1), "1/s": (0, 0, -1, 0), "W": (1, 2, -3, 0), "1": (0, 0, 0, 0),
    "m": (0, 1, 0, 0), "m/s": (0, 1, -1, 0), "rad": (0, 0, 0, 1), "N.m/rad": (1, 2, -2, -1),
    "kg": (1, 0, 0, 0), "1/s2": (0, 0, -2, 0), "s/m": (0, -1, 1, 0), "1/m": (0, -1, 0, 0),
    "Pa.s": (1, -1, -1, 0), "m3/s2": (0, 3, -2, 0),
}
DISPLAY_UNITS = {
    ("Pa", "bar"): 1e-5, ("rad/s", "rpm"): 60 / (2 * math.pi), ("m3/s", "l/min"): 6e4,
    ("m3/rad", "cm3/rev"): 2 * math.pi * 1e6, ("m/s", "km/h"): 3.6, ("1", "%"): 100.0,
    ("rad", "deg"): 180 / math.pi, ("s", "ms"): 1e3, ("J", "kJ"): 1e-3, ("W", "kW"): 1e-3,
    # 1 m3/(s.Pa) = 1e3 l / (1/60 min * 1e-5 bar); Pa^0.5 = 10^-2.5 bar^0.5
    ("m3/(s.Pa)", "l/(min.bar)"): 1e3 * 60 * 1e5, ("m3/(s.Pa0.5)", "l/(min.bar0.5)"): 1e3 * 60 * 1e5 ** 0.5,
    ("Pa/s", "bar/s"): 1e-5, ("m", "km"): 1e-3,
}


def test_units_have_base_exponents_and_display_units(model):
    MD = md_of(model)
    units = {u.name: u for u in MD.unitDefinitions}
    disp = {(u.name, d.name): d.factor for u in MD.unitDefinitions for d in u.displayUnits}
    if model.kind == "transmission":
        pa = units["Pa"].baseUnit
        assert (pa.kg, pa.m, pa.s) == (1, -1, -2)
        assert disp[("Pa", "bar")] == pytest.approx(1e-5)
        assert disp[("m3/s", "l/min")] == pytest.approx(6e4)
        assert disp[("m3/rad", "cm3/rev")] == pytest.approx(2 * math.pi * 1e6)
    if model.kind != "controller":
        assert disp[("rad/s", "rpm")] == pytest.approx(60 / (2 * math.pi))
    # Each FMU declares the units its own variables use, and no others.
    assert set(units) == {v.unit for v in MD.modelVariables if v.type == "Real"}
    for v in MD.modelVariables:
        if v.type == "Real":
            assert v.unit in units, v.name
            # The base exponents of every unit this model uses (but
            # m3/(s.Pa0.5), which FMI 2.0 cannot express).
            if v.unit != "m3/(s.Pa0.5)":
                b = units[v.unit].baseUnit
                assert b is not None, v.unit
                got = tuple(int(getattr(b, k) or 0) for k in ("kg", "m", "s", "rad"))
                assert got == BASE_UNITS[v.unit], (v.name, v.unit, got)
            # A display unit is one of its unit's.
            if v.displayUnit:
                assert (v.unit, v.displayUnit) in disp, (v.name, v.displayUnit)
                if (v.unit, v.displayUnit) in DISPLAY_UNITS:
                    assert disp[(v.unit, v.displayUnit)] == pytest.approx(DISPLAY_UNITS[(v.unit, v.displayUnit)])


def test_model_structure(model):
    if model.kind == "drivetrain":
        return _drivetrain_structure(md_of(model))
    if model.kind == "controller":
        return _controller_structure(md_of(model))
    MD = md_of(model)
    outs = {u.variable.name: u for u in MD.outputs}
    assert set(OUTPUTS) <= set(outs)
    direct = {u.variable.name: {d.name for d in u.dependencies} for u in MD.outputs}
    # Outputs that are states depend on themselves only (no direct feedthrough).
    assert direct["pump_pressure"] == {"pump_pressure"}
    assert direct["E_pump"] == {"E_pump"}
    assert direct["valve_flow"] == {"valve_opening", "pump_pressure", "motor_pressure"}
    # The swash plate's position is a state the pump flow depends on.
    pump_inputs = {"displacement_command", "displacement"} if model.id == HST else {f"pump{i}_on" for i in range(1, 5)}
    assert direct["pump_flow"] == {"pump_speed"} | pump_inputs
    states = [d.variable.derivative.name for d in MD.derivatives]
    assert states == ["pump_pressure", "motor_pressure", "motor_speed", "relief_lag_flow", "E_pump",
                      "E_load", "E_relief", "E_valve", "E_leakage", "E_friction", "E_makeup",
                      # contract v2 and the loss models' energies
                      "E_shaft", "E_motor_friction", "E_pump_friction", "E_idle", "E_motor_loss",
                      "E_inverter_loss"] + (["displacement"] if model.id == HST else [])
    ders = {d.variable.name: {k.name for k in d.dependencies} for d in MD.derivatives}
    assert ders["der(motor_speed)"] == {"motor_pressure", "motor_speed", "load_torque", "external_torque"}
    initial = {u.variable.name for u in MD.initialUnknowns}
    assert set(outs) <= initial and {d.variable.name for d in MD.derivatives} <= initial
    # w_s(0) = 0 whatever is set, and declared so (no initialisation loop
    # through a coupled drivetrain's torque), as are p_s(0) and the energies;
    # p_p(0) and what is computed from it depend on everything.
    deps = {u.variable.name: u.dependencies for u in MD.initialUnknowns}
    assert deps["motor_speed"] == [] and deps["pump_pressure"] is None
    assert MD.numberOfEventIndicators == 4


def test_initial_values_declared_independent_move_with_nothing(solver_model):
    """What the InitialUnknowns declare empty (the transmissions' w_s and
    p_s, every energy integral, ...) does not move in Initialization Mode,
    whatever input or parameter is set (each to another value in its
    range)."""
    model = solver_model
    MD = md_of(model)
    empty = [u.variable.name for u in MD.initialUnknowns if u.dependencies == []]
    want = {"shaft_twist", "E_in"} if model.kind == "drivetrain" else {"motor_speed", "motor_pressure", "E_pump"}
    assert want <= set(empty), empty
    inst = harness.Instance(model.fmu)
    f = inst.fmu
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    before = inst.get(empty)
    for v in MD.modelVariables:
        if v.type != "Real" or v.causality not in ("input", "parameter"):
            continue
        lo = float(v.min) if v.min is not None else -1e3
        hi = float(v.max) if v.max is not None else math.inf
        start = float(v.start)
        new = start * 1.5 if 0 < start * 1.5 <= hi else (lo + hi) / 2 if hi < 1e300 else start + 1.0
        inst.set({v.name: new})
        assert inst.get(empty) == before, v.name
        inst.set({v.name: start})
    inst.free()


def _drivetrain_structure(MD):
    """docs/Drivetrain.md's equations: T_s = k theta + c (w_m - i w_w) feeds
    the motor speed through to the torque; every other output is a state or
    a function of the states."""
    outs = {u.variable.name: u for u in MD.outputs}
    assert set(DRIVETRAIN_OUTPUTS) <= set(outs)
    direct = {u.variable.name: {d.name for d in u.dependencies} for u in MD.outputs}
    assert direct["torque_on_motor"] == direct["shaft_torque"] == {"motor_speed", "shaft_twist", "wheel_speed"}
    assert direct["vehicle_speed"] == direct["gearbox_input_speed"] == direct["wheel_speed"] == {"wheel_speed"}
    assert direct["shaft_twist"] == {"shaft_twist"}
    assert direct["distance"] == {"distance"}
    assert direct["E_stored"] == {"wheel_speed", "shaft_twist"}
    for e in ["E_in", "E_damper", "E_gear", "E_rolling", "E_brake", "E_grade"]:
        assert direct[e] == {e}
    states = [d.variable.derivative.name for d in MD.derivatives]
    assert states == ["shaft_twist", "wheel_speed", "distance", "E_in", "E_damper", "E_gear", "E_rolling",
                      "E_brake", "E_grade"]
    ders = {d.variable.name: {k.name for k in d.dependencies} for d in MD.derivatives}
    assert ders["der(shaft_twist)"] == {"motor_speed", "wheel_speed"}
    assert ders["der(wheel_speed)"] == {"shaft_twist", "wheel_speed", "motor_speed", "road_grade", "brake_command"}
    assert ders["der(distance)"] == {"wheel_speed"}
    initial = {u.variable.name for u in MD.initialUnknowns}
    assert set(outs) <= initial and {d.variable.name for d in MD.derivatives} <= initial
    # Wheel stiction and the sign of the shaft torque.
    assert MD.numberOfEventIndicators == 2


def _controller_structure(MD):
    """A sampled controller: its outputs hold the last sample, so none
    depends directly on the input; no continuous state, no event indicator."""
    outs = {u.variable.name: u for u in MD.outputs}
    assert set(outs) == set(CONTROLLER_OUTPUTS) | set(CONTROLLER_DISCRETE_OUTPUTS)
    for u in MD.outputs:
        assert list(u.dependencies) == [], u.variable.name
    assert list(MD.derivatives) == []
    assert MD.numberOfEventIndicators == 0
    assert set(outs) <= {u.variable.name for u in MD.initialUnknowns}
