//! The variable table of `modelDescription/variables.toml` is the only
//! hand-written description of the FMU interface. This crate reads it and
//! writes everything derived from it: the Rust constants and structs the
//! model and the FMI layer use (through `build.rs`), and `modelDescription.xml`
//! plus the documentation's variable table (through `cargo xtask fmu`).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use toml::{Table, Value};

// Shared with the generated Rust, so both sides name the kinds alike.
include!("kinds.rs");

#[derive(Clone, Debug)]
pub struct Variable {
    pub name: String,
    pub vr: u32,
    pub causality: Causality,
    pub var_type: VarType,
    pub unit: Option<String>,
    pub display_unit: Option<String>,
    pub start_real: Option<f64>,
    pub start_bool: Option<bool>,
    pub min: Option<f64>,
    pub max: Option<f64>,
    /// `positive`: the value must be strictly above zero (FMI's min is inclusive).
    pub positive: bool,
    pub depends: Vec<String>,
    /// For a state derivative: the state it is the derivative of.
    pub derivative_of: Option<String>,
    pub description: String,
    /// The model identifiers that have this variable (all, unless the
    /// table says `models = [...]`).
    pub models: Vec<String>,
    /// Per-model start values and descriptions (`start_for`, `description_for`).
    pub start_for: BTreeMap<String, f64>,
    pub description_for: BTreeMap<String, String>,
}

impl Variable {
    /// The Rust field name: the variable name with anything that is not
    /// an identifier character dropped ("der(p)" becomes "der_p").
    pub fn field(&self) -> String {
        let mut f = String::new();
        for c in self.name.chars() {
            if c.is_ascii_alphanumeric() || c == '_' {
                f.push(c);
            } else if c == '(' {
                f.push('_');
            }
        }
        f
    }
}

#[derive(Clone, Debug)]
pub struct Unit {
    pub name: String,
    pub base: Option<BTreeMap<String, i64>>,
    pub display: Vec<(String, f64)>,
}

/// One FMU of the table: `[fmu]` holds what all share, each `[[model]]`
/// what is its own.
#[derive(Clone, Debug)]
pub struct ModelInfo {
    pub model_identifier: String,
    pub model_name: String,
    pub description: String,
    pub author: String,
    pub version: String,
    pub license: String,
    pub generation_tool: String,
    pub default_start: f64,
    pub default_stop: f64,
    pub default_tolerance: f64,
    pub default_step: f64,
    pub event_indicators: u32,
    pub log_categories: Vec<(String, String)>,
}

#[derive(Clone, Debug)]
pub struct Table_ {
    /// The model this table describes: the first of `models` for the whole
    /// table, the selected one after [`VariableTable::for_model`].
    pub model: ModelInfo,
    pub models: Vec<ModelInfo>,
    pub guid: String,
    /// The hand-written text, hashed with a model identifier into its GUID.
    source: String,
    pub units: Vec<Unit>,
    pub variables: Vec<Variable>,
}

pub use Table_ as VariableTable;

fn req_str(t: &Table, key: &str, ctx: &str) -> Result<String, String> {
    t.get(key)
        .and_then(Value::as_str)
        .map(str::to_owned)
        .ok_or_else(|| format!("{ctx}: missing string field `{key}`"))
}

fn opt_str(t: &Table, key: &str) -> Option<String> {
    t.get(key).and_then(Value::as_str).map(str::to_owned)
}

fn as_f64(v: &Value) -> Option<f64> {
    match v {
        Value::Float(f) => Some(*f),
        Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

fn req_f64(t: &Table, key: &str, ctx: &str) -> Result<f64, String> {
    t.get(key)
        .and_then(as_f64)
        .ok_or_else(|| format!("{ctx}: missing number field `{key}`"))
}

/// The types of the generated variable table, emitted with it so that the
/// library has no hand-written copy of them.
const RUST_TYPES: &str = concat!(
    include_str!("kinds.rs"),
    r#"
/// One row of the table, as the FMI layer needs it to check a call.
#[derive(Clone, Copy, Debug)]
pub struct Variable {
    pub name: &'static str,
    pub vr: u32,
    pub var_type: VarType,
    pub causality: Causality,
    pub unit: &'static str,
    /// Declared bounds (inclusive); infinite where none is declared.
    pub min: f64,
    pub max: f64,
    /// The value must be strictly above `min`.
    pub positive: bool,
    /// Bit i: model `MODELS[i]` has this variable.
    pub models: u32,
}

impl Variable {
    pub fn in_model(&self, model: usize) -> bool {
        model < 32 && self.models & (1 << model) != 0
    }
}

/// One FMU of the table.
#[derive(Clone, Copy, Debug)]
pub struct ModelSpec {
    pub identifier: &'static str,
    pub guid: &'static str,
    pub default_tolerance: f64,
}
"#
);

/// 128-bit FNV-1a, enough to give every distinct interface its own GUID.
fn fnv1a_128(data: &[u8]) -> u128 {
    let mut h: u128 = 0x6c62272e07bb014262b821756295c58d;
    let prime: u128 = 0x0000000001000000000000000000013B;
    for &b in data {
        h ^= b as u128;
        h = h.wrapping_mul(prime);
    }
    h
}

fn guid_of(text: &str) -> String {
    let h = fnv1a_128(text.as_bytes());
    let s = format!("{h:032x}");
    format!(
        "{{{}-{}-{}-{}-{}}}",
        &s[0..8],
        &s[8..12],
        &s[12..16],
        &s[16..20],
        &s[20..32]
    )
}

impl VariableTable {
    pub fn parse(text: &str) -> Result<Self, String> {
        let root: Table = text.parse().map_err(|e| format!("variables.toml: {e}"))?;
        let m = root
            .get("fmu")
            .and_then(Value::as_table)
            .ok_or("variables.toml: missing [fmu]")?;
        let log_categories = m
            .get("log_categories")
            .and_then(Value::as_array)
            .ok_or("[fmu]: missing log_categories")?
            .iter()
            .map(|c| {
                let a = c
                    .as_array()
                    .ok_or("log category must be [name, description]")?;
                match (
                    a.first().and_then(Value::as_str),
                    a.get(1).and_then(Value::as_str),
                ) {
                    (Some(n), Some(d)) => Ok((n.to_owned(), d.to_owned())),
                    _ => Err("log category must be [name, description]".to_owned()),
                }
            })
            .collect::<Result<Vec<_>, String>>()?;
        let mut models = Vec::new();
        for mm in root
            .get("model")
            .and_then(Value::as_array)
            .ok_or("variables.toml: no [[model]]")?
        {
            let mm = mm.as_table().ok_or("[[model]] must be a table")?;
            // A model's own key wins over the shared one in [fmu].
            let s = |key: &str| req_str(mm, key, "[[model]]").or_else(|_| req_str(m, key, "[fmu]"));
            let f = |key: &str| req_f64(mm, key, "[[model]]").or_else(|_| req_f64(m, key, "[fmu]"));
            let info = ModelInfo {
                model_identifier: s("model_identifier")?,
                model_name: s("model_name")?,
                description: s("description")?,
                author: s("author")?,
                version: s("version")?,
                license: s("license")?,
                generation_tool: s("generation_tool")?,
                default_start: f("default_start")?,
                default_stop: f("default_stop")?,
                default_tolerance: f("default_tolerance")?,
                default_step: f("default_step")?,
                event_indicators: f("event_indicators")? as u32,
                log_categories: log_categories.clone(),
            };
            if models
                .iter()
                .any(|o: &ModelInfo| o.model_identifier == info.model_identifier)
            {
                return Err(format!("model {} defined twice", info.model_identifier));
            }
            models.push(info);
        }
        if models.is_empty() || models.len() > 32 {
            return Err("variables.toml: between 1 and 32 [[model]] entries".to_owned());
        }
        let model_ids: Vec<String> = models.iter().map(|m| m.model_identifier.clone()).collect();

        let mut units = Vec::new();
        for u in root
            .get("unit")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            let u = u.as_table().ok_or("[[unit]] must be a table")?;
            let name = req_str(u, "name", "[[unit]]")?;
            let base = match u.get("base") {
                None => None,
                Some(b) => {
                    let b = b
                        .as_table()
                        .ok_or(format!("unit {name}: base must be a table"))?;
                    let mut map = BTreeMap::new();
                    for (k, v) in b {
                        if !["kg", "m", "s", "A", "K", "mol", "cd", "rad"].contains(&k.as_str()) {
                            return Err(format!("unit {name}: unknown base unit {k}"));
                        }
                        let e = v
                            .as_integer()
                            .ok_or(format!("unit {name}: exponent of {k} must be an integer"))?;
                        map.insert(k.clone(), e);
                    }
                    Some(map)
                }
            };
            let mut display = Vec::new();
            for d in u
                .get("display")
                .and_then(Value::as_array)
                .into_iter()
                .flatten()
            {
                let a = d
                    .as_array()
                    .ok_or(format!("unit {name}: display entries are [name, factor]"))?;
                match (a.first().and_then(Value::as_str), a.get(1).and_then(as_f64)) {
                    (Some(n), Some(f)) => display.push((n.to_owned(), f)),
                    _ => return Err(format!("unit {name}: display entries are [name, factor]")),
                }
            }
            units.push(Unit {
                name,
                base,
                display,
            });
        }

        let mut variables: Vec<Variable> = Vec::new();
        for (i, v) in root
            .get("variable")
            .and_then(Value::as_array)
            .ok_or("variables.toml: no [[variable]]")?
            .iter()
            .enumerate()
        {
            let v = v.as_table().ok_or("[[variable]] must be a table")?;
            let name = req_str(v, "name", "[[variable]]")?;
            let ctx = format!("variable {name}");
            let ident = |n: &str| {
                n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                    && !n.starts_with(|c: char| c.is_ascii_digit())
            };
            let is_der =
                name.starts_with("der(") && name.ends_with(')') && ident(&name[4..name.len() - 1]);
            if !ident(&name) && !is_der {
                return Err(format!(
                    "{ctx}: names must be identifiers or der(identifier)"
                ));
            }
            if variables.iter().any(|o| o.name == name) {
                return Err(format!("{ctx}: defined twice"));
            }
            let causality = match req_str(v, "causality", &ctx)?.as_str() {
                "parameter" => Causality::Parameter,
                "input" => Causality::Input,
                "output" => Causality::Output,
                "local" => Causality::Local,
                c => return Err(format!("{ctx}: unknown causality {c}")),
            };
            let var_type = match req_str(v, "type", &ctx)?.as_str() {
                "Real" => VarType::Real,
                "Boolean" => VarType::Boolean,
                "Integer" => VarType::Integer,
                t => return Err(format!("{ctx}: unsupported type {t}")),
            };
            let unit = opt_str(v, "unit");
            let display_unit = opt_str(v, "display_unit");
            if let Some(un) = &unit {
                let Some(u) = units.iter().find(|u| &u.name == un) else {
                    return Err(format!("{ctx}: unit {un} is not declared"));
                };
                if let Some(du) = &display_unit {
                    if !u.display.iter().any(|(n, _)| n == du) {
                        return Err(format!("{ctx}: display unit {du} is not declared for {un}"));
                    }
                }
            } else if var_type == VarType::Real {
                return Err(format!("{ctx}: every Real needs a unit"));
            }
            let (start_real, start_bool) = match (var_type, v.get("start")) {
                (VarType::Real, Some(s)) => (Some(as_f64(s).ok_or(format!("{ctx}: start"))?), None),
                (VarType::Integer, Some(s)) => (
                    Some(
                        s.as_integer()
                            .ok_or(format!("{ctx}: start must be an integer"))?
                            as f64,
                    ),
                    None,
                ),
                (VarType::Boolean, Some(s)) => {
                    (None, Some(s.as_bool().ok_or(format!("{ctx}: start"))?))
                }
                (_, None) => (None, None),
            };
            let has_start = start_real.is_some() || start_bool.is_some();
            let computed = matches!(causality, Causality::Output | Causality::Local);
            if computed == has_start {
                return Err(format!(
                    "{ctx}: inputs and parameters need a start value, outputs and locals (calculated) must not have one"
                ));
            }
            let depends = v
                .get("depends")
                .and_then(Value::as_array)
                .map(|a| {
                    a.iter()
                        .filter_map(Value::as_str)
                        .map(str::to_owned)
                        .collect()
                })
                .unwrap_or_default();
            let positive = match opt_str(v, "check").as_deref() {
                None => false,
                Some("positive") => true,
                Some(c) => return Err(format!("{ctx}: unknown check {c}")),
            };
            let min = v.get("min").and_then(as_f64);
            let max = v.get("max").and_then(as_f64);
            if let (Some(s), Some(lo)) = (start_real, min) {
                if s < lo {
                    return Err(format!("{ctx}: start below min"));
                }
            }
            if let (Some(s), Some(hi)) = (start_real, max) {
                if s > hi {
                    return Err(format!("{ctx}: start above max"));
                }
            }
            let vmodels = match v.get("models") {
                None => model_ids.clone(),
                Some(a) => {
                    let list: Vec<String> = a
                        .as_array()
                        .ok_or(format!("{ctx}: models must be a list"))?
                        .iter()
                        .map(|x| x.as_str().map(str::to_owned))
                        .collect::<Option<_>>()
                        .ok_or(format!("{ctx}: models must be a list of identifiers"))?;
                    if let Some(bad) = list.iter().find(|x| !model_ids.contains(x)) {
                        return Err(format!("{ctx}: unknown model {bad}"));
                    }
                    list
                }
            };
            // `start_for` / `description_for`: tables keyed by the models
            // that have the variable.
            let per_model = |key: &str| -> Result<Vec<(String, Value)>, String> {
                let mut out = Vec::new();
                for (k, x) in v.get(key).and_then(Value::as_table).into_iter().flatten() {
                    if !vmodels.contains(k) {
                        return Err(format!("{ctx}: {key} names {k}, which lacks the variable"));
                    }
                    out.push((k.clone(), x.clone()));
                }
                Ok(out)
            };
            let mut start_for = BTreeMap::new();
            for (k, x) in per_model("start_for")? {
                let x = as_f64(&x).ok_or(format!("{ctx}: start_for.{k} must be a number"))?;
                if start_real.is_none()
                    || min.is_some_and(|lo| x < lo)
                    || max.is_some_and(|hi| x > hi)
                {
                    return Err(format!(
                        "{ctx}: start_for.{k} out of range or not a Real/Integer start"
                    ));
                }
                start_for.insert(k, x);
            }
            let mut description_for = BTreeMap::new();
            for (k, x) in per_model("description_for")? {
                let d = x
                    .as_str()
                    .ok_or(format!("{ctx}: description_for.{k} must be a string"))?;
                description_for.insert(k, d.to_owned());
            }
            variables.push(Variable {
                models: vmodels,
                start_for,
                description_for,
                name,
                vr: (i + 1) as u32,
                causality,
                var_type,
                unit,
                display_unit,
                start_real,
                start_bool,
                min,
                max,
                positive,
                depends,
                derivative_of: opt_str(v, "derivative_of"),
                description: req_str(v, "description", &ctx)?,
            });
        }
        let states: Vec<String> = variables
            .iter()
            .filter_map(|v| v.derivative_of.clone())
            .collect();
        for v in &variables {
            if let Some(st) = &v.derivative_of {
                match variables.iter().find(|o| &o.name == st) {
                    Some(o) if o.var_type == VarType::Real && o.derivative_of.is_none() => {}
                    _ => {
                        return Err(format!(
                            "variable {}: derivative of {st}, which is not a Real variable",
                            v.name
                        ))
                    }
                }
                if v.causality != Causality::Local || v.var_type != VarType::Real {
                    return Err(format!(
                        "variable {}: a derivative must be a Real local",
                        v.name
                    ));
                }
            }
            for d in &v.depends {
                match variables.iter().find(|o| &o.name == d) {
                    Some(o) if o.causality == Causality::Input || states.contains(&o.name) => {}
                    _ => {
                        return Err(format!(
                            "variable {}: depends on {d}, which is neither an input nor a state",
                            v.name
                        ))
                    }
                }
            }
        }
        for v in &variables {
            // A dependency on a variable a model lacks is dropped from that
            // model's table; a derivative must have its state.
            if let Some(d) = &v.derivative_of {
                let o = variables.iter().find(|o| &o.name == d).unwrap();
                if let Some(m) = v.models.iter().find(|m| !o.models.contains(m)) {
                    return Err(format!(
                        "variable {}: refers to {d}, which model {m} lacks",
                        v.name
                    ));
                }
            }
        }
        Ok(VariableTable {
            model: models[0].clone(),
            guid: guid_of(&format!("{}\n{text}", models[0].model_identifier)),
            models,
            source: text.to_owned(),
            units,
            variables,
        })
    }

    /// The table of one model: its variables only (with their value
    /// references unchanged, so a variable has one reference in every
    /// model), its own start values and descriptions, and its own GUID.
    pub fn for_model(&self, id: &str) -> Option<VariableTable> {
        let model = self
            .models
            .iter()
            .find(|m| m.model_identifier == id)?
            .clone();
        let variables = self
            .variables
            .iter()
            .filter(|v| v.models.iter().any(|m| m == id))
            .map(|v| {
                let mut v = v.clone();
                if let Some(s) = v.start_for.get(id) {
                    v.start_real = Some(*s);
                }
                if let Some(d) = v.description_for.get(id) {
                    v.description = d.clone();
                }
                v.depends.retain(|d| {
                    self.variables
                        .iter()
                        .any(|o| &o.name == d && o.models.iter().any(|m| m == id))
                });
                v
            })
            .collect();
        Some(VariableTable {
            guid: guid_of(&format!("{id}\n{}", self.source)),
            model,
            models: self.models.clone(),
            source: self.source.clone(),
            units: self.units.clone(),
            variables,
        })
    }

    /// The tables of every model, in `[[model]]` order.
    pub fn per_model(&self) -> Vec<VariableTable> {
        self.models
            .iter()
            .map(|m| self.for_model(&m.model_identifier).unwrap())
            .collect()
    }

    fn model_mask(&self, v: &Variable) -> u32 {
        self.models
            .iter()
            .enumerate()
            .filter(|(_, m)| v.models.contains(&m.model_identifier))
            .fold(0, |acc, (i, _)| acc | 1 << i)
    }

    fn index_of(&self, name: &str) -> usize {
        self.variables.iter().position(|v| v.name == name).unwrap() + 1
    }

    /// The FMI 2.0 co-simulation modelDescription.xml.
    pub fn model_description_xml(&self) -> String {
        let m = &self.model;
        let mut x = String::new();
        let _ = writeln!(x, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
        let _ = writeln!(
            x,
            "<!-- Generated from modelDescription/variables.toml; do not edit. -->"
        );
        let _ = writeln!(
            x,
            r#"<fmiModelDescription fmiVersion="2.0" modelName="{}" guid="{}" description="{}" author="{}" version="{}" license="{}" generationTool="{}" variableNamingConvention="flat" numberOfEventIndicators="{}">"#,
            esc(&m.model_name),
            self.guid,
            esc(&m.description),
            esc(&m.author),
            esc(&m.version),
            esc(&m.license),
            esc(&m.generation_tool),
            m.event_indicators
        );
        let _ = writeln!(
            x,
            r#"  <ModelExchange modelIdentifier="{}" needsExecutionTool="false" completedIntegratorStepNotNeeded="false" canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="true" canSerializeFMUstate="true" providesDirectionalDerivative="true"/>"#,
            esc(&m.model_identifier)
        );
        let _ = writeln!(
            x,
            r#"  <CoSimulation modelIdentifier="{}" needsExecutionTool="false" canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false" canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="true" canSerializeFMUstate="true" providesDirectionalDerivative="true"/>"#,
            esc(&m.model_identifier)
        );
        let _ = writeln!(x, "  <UnitDefinitions>");
        for u in &self.units {
            let _ = writeln!(x, r#"    <Unit name="{}">"#, esc(&u.name));
            if let Some(b) = &u.base {
                let attrs: String = b.iter().map(|(k, e)| format!(r#" {k}="{e}""#)).collect();
                let _ = writeln!(x, "      <BaseUnit{attrs}/>");
            }
            for (n, f) in &u.display {
                let _ = writeln!(
                    x,
                    r#"      <DisplayUnit name="{}" factor="{f:?}"/>"#,
                    esc(n)
                );
            }
            let _ = writeln!(x, "    </Unit>");
        }
        let _ = writeln!(x, "  </UnitDefinitions>");
        let _ = writeln!(x, "  <LogCategories>");
        for (n, d) in &m.log_categories {
            let _ = writeln!(
                x,
                r#"    <Category name="{}" description="{}"/>"#,
                esc(n),
                esc(d)
            );
        }
        let _ = writeln!(x, "  </LogCategories>");
        let _ = writeln!(
            x,
            r#"  <DefaultExperiment startTime="{:?}" stopTime="{:?}" tolerance="{:?}" stepSize="{:?}"/>"#,
            m.default_start, m.default_stop, m.default_tolerance, m.default_step
        );
        let _ = writeln!(x, "  <ModelVariables>");
        for (i, v) in self.variables.iter().enumerate() {
            let (causality, variability) = match (v.causality, v.var_type) {
                (Causality::Parameter, _) => ("parameter", "fixed"),
                (Causality::Input, VarType::Boolean | VarType::Integer) => ("input", "discrete"),
                (Causality::Input, VarType::Real) => ("input", "continuous"),
                (Causality::Output, VarType::Real) => ("output", "continuous"),
                (Causality::Output, VarType::Boolean | VarType::Integer) => ("output", "discrete"),
                (Causality::Local, VarType::Real) => ("local", "continuous"),
                (Causality::Local, _) => ("local", "discrete"),
            };
            let initial = match v.causality {
                Causality::Parameter => r#" initial="exact""#,
                Causality::Output | Causality::Local => r#" initial="calculated""#,
                Causality::Input => "",
            };
            let _ = writeln!(x, "    <!-- index {} -->", i + 1);
            let _ = writeln!(
                x,
                r#"    <ScalarVariable name="{}" valueReference="{}" causality="{causality}" variability="{variability}"{initial} description="{}">"#,
                esc(&v.name),
                v.vr,
                esc(&v.description)
            );
            match v.var_type {
                VarType::Real => {
                    let mut a = String::new();
                    if let Some(u) = &v.unit {
                        let _ = write!(a, r#" unit="{}""#, esc(u));
                    }
                    if let Some(u) = &v.display_unit {
                        let _ = write!(a, r#" displayUnit="{}""#, esc(u));
                    }
                    if let Some(lo) = v.min {
                        let _ = write!(a, r#" min="{lo:?}""#);
                    }
                    if let Some(hi) = v.max {
                        let _ = write!(a, r#" max="{hi:?}""#);
                    }
                    if let Some(s) = v.start_real {
                        let _ = write!(a, r#" start="{s:?}""#);
                    }
                    if let Some(st) = &v.derivative_of {
                        let _ = write!(a, r#" derivative="{}""#, self.index_of(st));
                    }
                    let _ = writeln!(x, "      <Real{a}/>");
                }
                VarType::Integer => {
                    let mut a = String::new();
                    for (attr, val) in [("min", v.min), ("max", v.max), ("start", v.start_real)] {
                        if let Some(val) = val {
                            let _ = write!(a, r#" {attr}="{}""#, val as i64);
                        }
                    }
                    let _ = writeln!(x, "      <Integer{a}/>");
                }
                VarType::Boolean => {
                    let s = v
                        .start_bool
                        .map(|b| format!(r#" start="{b}""#))
                        .unwrap_or_default();
                    let _ = writeln!(x, "      <Boolean{s}/>");
                }
            }
            let _ = writeln!(x, "    </ScalarVariable>");
        }
        let _ = writeln!(x, "  </ModelVariables>");
        let _ = writeln!(x, "  <ModelStructure>");
        let outputs: Vec<&Variable> = self
            .variables
            .iter()
            .filter(|v| v.causality == Causality::Output)
            .collect();
        let deps_of = |v: &Variable| -> String {
            let mut idx: Vec<usize> = v.depends.iter().map(|d| self.index_of(d)).collect();
            idx.sort_unstable();
            let list: Vec<String> = idx.iter().map(|i| i.to_string()).collect();
            let kinds: Vec<&str> = idx.iter().map(|_| "dependent").collect();
            format!(
                r#" dependencies="{}" dependenciesKind="{}""#,
                list.join(" "),
                kinds.join(" ")
            )
        };
        let _ = writeln!(x, "    <Outputs>");
        for v in &outputs {
            let _ = writeln!(
                x,
                r#"      <Unknown index="{}"{}/>"#,
                self.index_of(&v.name),
                deps_of(v)
            );
        }
        let _ = writeln!(x, "    </Outputs>");
        let derivatives: Vec<&Variable> = self
            .variables
            .iter()
            .filter(|v| v.derivative_of.is_some())
            .collect();
        let _ = writeln!(x, "    <Derivatives>");
        for v in &derivatives {
            let _ = writeln!(
                x,
                r#"      <Unknown index="{}"{}/>"#,
                self.index_of(&v.name),
                deps_of(v)
            );
        }
        let _ = writeln!(x, "    </Derivatives>");
        // No dependencies attribute here: at initialisation every unknown may
        // depend on every input and parameter (the paper's p_p(0) does).
        let _ = writeln!(x, "    <InitialUnknowns>");
        let mut initial: Vec<usize> = outputs.iter().map(|v| self.index_of(&v.name)).collect();
        for v in &derivatives {
            initial.push(self.index_of(&v.name));
            initial.push(self.index_of(v.derivative_of.as_ref().unwrap()));
        }
        initial.sort_unstable();
        initial.dedup();
        for i in initial {
            let _ = writeln!(x, r#"      <Unknown index="{i}"/>"#);
        }
        let _ = writeln!(x, "    </InitialUnknowns>");
        let _ = writeln!(x, "  </ModelStructure>");
        let _ = writeln!(x, "</fmiModelDescription>");
        x
    }

    /// Rust source for `src/variables.rs` (through build.rs and include!).
    pub fn rust_source(&self) -> String {
        let mut r = String::new();
        let _ = writeln!(
            r,
            "// Generated by build.rs from modelDescription/variables.toml; do not edit."
        );
        r.push_str(RUST_TYPES);
        let per_model = self.per_model();
        let _ = writeln!(
            r,
            "/// The FMUs this binary implements, in `[[model]]` order."
        );
        let _ = writeln!(r, "pub const MODELS: [ModelSpec; {}] = [", per_model.len());
        for t in &per_model {
            let _ = writeln!(
                r,
                "    ModelSpec {{ identifier: {:?}, guid: {:?}, default_tolerance: {:?} }},",
                t.model.model_identifier, t.guid, t.model.default_tolerance
            );
        }
        let _ = writeln!(r, "];");
        let _ = writeln!(r, "/// The first model's, for callers that know only one.");
        let _ = writeln!(r, "pub const GUID: &str = MODELS[0].guid;");
        let _ = writeln!(
            r,
            "pub const MODEL_IDENTIFIER: &str = MODELS[0].identifier;"
        );
        let _ = writeln!(
            r,
            "pub const DEFAULT_TOLERANCE: f64 = MODELS[0].default_tolerance;"
        );
        let cats: Vec<String> = self
            .model
            .log_categories
            .iter()
            .map(|(n, _)| format!("{n:?}"))
            .collect();
        let _ = writeln!(
            r,
            "pub const LOG_CATEGORIES: &[&str] = &[{}];",
            cats.join(", ")
        );
        let _ = writeln!(r, "/// Value references, by variable name.");
        let _ = writeln!(r, "pub mod vr {{");
        for v in &self.variables {
            let _ = writeln!(
                r,
                "    pub const {}: u32 = {};",
                v.field().to_uppercase(),
                v.vr
            );
        }
        let _ = writeln!(r, "}}");

        let _ = writeln!(r, "pub const VARIABLES: &[Variable] = &[");
        for v in &self.variables {
            let _ = writeln!(
                r,
                "    Variable {{ name: {:?}, vr: {}, var_type: VarType::{:?}, causality: Causality::{:?}, unit: {:?}, min: {}, max: {}, positive: {}, models: {:#b} }},",
                v.name,
                v.vr,
                v.var_type,
                v.causality,
                v.unit.clone().unwrap_or_default(),
                v.min.map_or("f64::NEG_INFINITY".to_owned(), |m| format!("{m:?}")),
                v.max.map_or("f64::INFINITY".to_owned(), |m| format!("{m:?}")),
                v.positive,
                self.model_mask(v)
            );
        }
        let _ = writeln!(r, "];");

        let ders: Vec<&Variable> = self
            .variables
            .iter()
            .filter(|v| v.derivative_of.is_some())
            .collect();
        let state_vrs: Vec<String> = ders
            .iter()
            .map(|d| {
                self.variables[self.index_of(d.derivative_of.as_ref().unwrap()) - 1]
                    .vr
                    .to_string()
            })
            .collect();
        let der_vrs: Vec<String> = ders.iter().map(|d| d.vr.to_string()).collect();
        let _ = writeln!(
            r,
            "/// Value references of the continuous states, in state-vector order."
        );
        let _ = writeln!(
            r,
            "pub const STATE_VRS: [u32; {}] = [{}];",
            ders.len(),
            state_vrs.join(", ")
        );
        let _ = writeln!(
            r,
            "/// Value references of the state derivatives, in the same order."
        );
        let _ = writeln!(
            r,
            "pub const DERIVATIVE_VRS: [u32; {}] = [{}];",
            ders.len(),
            der_vrs.join(", ")
        );
        let _ = writeln!(
            r,
            "pub const NUMBER_OF_EVENT_INDICATORS: usize = {};",
            self.model.event_indicators
        );
        for (sname, causality) in [
            ("Parameters", Causality::Parameter),
            ("Inputs", Causality::Input),
            ("Outputs", Causality::Output),
            ("Locals", Causality::Local),
        ] {
            let vars: Vec<&Variable> = self
                .variables
                .iter()
                .filter(|v| v.causality == causality)
                .collect();
            let _ = writeln!(
                r,
                "#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]"
            );
            let _ = writeln!(r, "#[allow(non_snake_case)]");
            let _ = writeln!(r, "pub struct {sname} {{");
            for v in &vars {
                let ty = match v.var_type {
                    VarType::Real => "f64",
                    VarType::Integer => "i32",
                    VarType::Boolean => "bool",
                };
                let unit = v
                    .unit
                    .as_deref()
                    .map(|u| format!(" [{u}]"))
                    .unwrap_or_default();
                let _ = writeln!(r, "    /// {}{unit}", v.description.replace('\n', " "));
                let _ = writeln!(r, "    pub {}: {ty},", v.field());
            }
            let _ = writeln!(r, "}}");
            let _ = writeln!(r, "impl Default for {sname} {{");
            let _ = writeln!(r, "    fn default() -> Self {{");
            let _ = writeln!(r, "        Self {{");
            for v in &vars {
                let val = match (v.var_type, v.start_real, v.start_bool) {
                    (VarType::Real, Some(s), _) => format!("{s:?}"),
                    (VarType::Real, None, _) => "0.0".to_owned(),
                    (VarType::Integer, Some(s), _) => format!("{}", s as i64),
                    (VarType::Integer, None, _) => "0".to_owned(),
                    (VarType::Boolean, _, Some(b)) => format!("{b}"),
                    (VarType::Boolean, _, None) => "false".to_owned(),
                };
                let _ = writeln!(r, "            {}: {val},", v.field());
            }
            let _ = writeln!(r, "        }}");
            let _ = writeln!(r, "    }}");
            let _ = writeln!(r, "}}");
            let _ = writeln!(r, "impl {sname} {{");
            let _ = writeln!(
                r,
                "    /// The start values of model `MODELS[model]`, where they differ from the table's."
            );
            let _ = writeln!(
                r,
                "    #[allow(unused_mut, clippy::match_single_binding, clippy::single_match)]"
            );
            let _ = writeln!(r, "    pub fn for_model(model: usize) -> Self {{");
            let _ = writeln!(r, "        let mut s = Self::default();");
            let _ = writeln!(r, "        match model {{");
            for (i, m) in self.models.iter().enumerate() {
                let sets: Vec<String> = vars
                    .iter()
                    .filter_map(|v| {
                        let x = v.start_for.get(&m.model_identifier)?;
                        Some(match v.var_type {
                            VarType::Integer => format!("s.{} = {};", v.field(), *x as i64),
                            _ => format!("s.{} = {x:?};", v.field()),
                        })
                    })
                    .collect();
                if !sets.is_empty() {
                    let _ = writeln!(r, "            {i} => {{ {} }}", sets.join(" "));
                }
            }
            let _ = writeln!(r, "            _ => {{}}");
            let _ = writeln!(r, "        }}");
            let _ = writeln!(r, "        s");
            let _ = writeln!(r, "    }}");
            for (ty, tname) in [
                (VarType::Real, "f64"),
                (VarType::Integer, "i32"),
                (VarType::Boolean, "bool"),
            ] {
                let fname = match ty {
                    VarType::Real => "real",
                    VarType::Integer => "integer",
                    VarType::Boolean => "boolean",
                };
                let _ = writeln!(r, "    #[allow(clippy::match_single_binding)]");
                let _ = writeln!(
                    r,
                    "    pub fn {fname}(&self, vr: u32) -> Option<{tname}> {{"
                );
                let _ = writeln!(r, "        match vr {{");
                for v in vars.iter().filter(|v| v.var_type == ty) {
                    let _ = writeln!(r, "            {} => Some(self.{}),", v.vr, v.field());
                }
                let _ = writeln!(r, "            _ => None,");
                let _ = writeln!(r, "        }}");
                let _ = writeln!(r, "    }}");
                let _ = writeln!(r, "    #[allow(clippy::match_single_binding)]");
                let _ = writeln!(
                    r,
                    "    pub fn {fname}_mut(&mut self, vr: u32) -> Option<&mut {tname}> {{"
                );
                let _ = writeln!(r, "        match vr {{");
                for v in vars.iter().filter(|v| v.var_type == ty) {
                    let _ = writeln!(r, "            {} => Some(&mut self.{}),", v.vr, v.field());
                }
                let _ = writeln!(r, "            _ => None,");
                let _ = writeln!(r, "        }}");
                let _ = writeln!(r, "    }}");
            }
            let _ = writeln!(r, "}}");
        }
        r
    }

    /// An HTML table of every variable, for documentation/index.html.
    pub fn html_variable_table(&self) -> String {
        let mut h = String::new();
        for (title, c) in [
            ("Inputs", Causality::Input),
            ("Outputs", Causality::Output),
            ("Parameters", Causality::Parameter),
            ("States and derivatives (locals)", Causality::Local),
        ] {
            let _ = writeln!(h, "<h3>{title}</h3>");
            let _ = writeln!(
                h,
                "<table>\n<tr><th>name</th><th>vr</th><th>type</th><th>unit</th><th>display unit</th><th>start</th><th>min</th><th>max</th><th>description</th></tr>"
            );
            for v in self.variables.iter().filter(|v| v.causality == c) {
                let start = match (v.start_real, v.start_bool) {
                    (Some(s), _) if v.var_type == VarType::Integer => format!("{}", s as i64),
                    (Some(s), _) => format!("{s:?}"),
                    (_, Some(b)) => b.to_string(),
                    _ => "(calculated)".to_owned(),
                };
                let min = match (v.min, v.positive) {
                    (Some(m), true) => format!("&gt; {m:?}"),
                    (Some(m), false) => format!("{m:?}"),
                    _ => String::new(),
                };
                let _ = writeln!(
                    h,
                    "<tr><td><code>{}</code></td><td>{}</td><td>{:?}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                    esc(&v.name),
                    v.vr,
                    v.var_type,
                    esc(v.unit.as_deref().unwrap_or("")),
                    esc(v.display_unit.as_deref().unwrap_or("")),
                    start,
                    min,
                    v.max.map(|m| format!("{m:?}")).unwrap_or_default(),
                    esc(&v.description)
                );
            }
            let _ = writeln!(h, "</table>");
        }
        h
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;

    const TABLE: &str = include_str!("../../variables.toml");

    #[test]
    fn the_table_parses_and_references_are_unique() {
        let t = VariableTable::parse(TABLE).unwrap();
        let mut vrs: Vec<u32> = t.variables.iter().map(|v| v.vr).collect();
        vrs.dedup();
        assert_eq!(vrs.len(), t.variables.len());
    }

    #[test]
    fn any_edit_changes_the_guid() {
        let a = VariableTable::parse(TABLE).unwrap().guid;
        let b = VariableTable::parse(&format!("{TABLE}\n# edit\n"))
            .unwrap()
            .guid;
        assert_ne!(a, b);
    }

    #[test]
    fn each_model_gets_its_variables_starts_and_guid() {
        let t = VariableTable::parse(TABLE).unwrap();
        let [d, h] = [
            t.models[0].model_identifier.clone(),
            t.models[1].model_identifier.clone(),
        ];
        let (td, th) = (t.for_model(&d).unwrap(), t.for_model(&h).unwrap());
        assert_ne!(td.guid, th.guid);
        let has = |t: &VariableTable, n: &str| t.variables.iter().any(|v| v.name == n);
        assert!(has(&td, "pump1_on") && !has(&th, "pump1_on"));
        assert!(has(&th, "displacement_command") && !has(&td, "displacement_command"));
        let start = |t: &VariableTable, n: &str| {
            t.variables
                .iter()
                .find(|v| v.name == n)
                .unwrap()
                .start_real
                .unwrap()
        };
        assert_eq!(start(&td, "pump_leakage"), 5.4e-12);
        assert_eq!(start(&th, "pump_leakage"), 2.7e-12);
        // A shared variable keeps its value reference; a dependency the
        // model lacks is dropped from its table.
        let vr = |t: &VariableTable, n: &str| t.variables.iter().find(|v| v.name == n).unwrap().vr;
        assert_eq!(vr(&td, "pump_flow"), vr(&th, "pump_flow"));
        let deps = |t: &VariableTable| {
            t.variables
                .iter()
                .find(|v| v.name == "pump_flow")
                .unwrap()
                .depends
                .clone()
        };
        assert!(deps(&th).iter().all(|d| has(&th, d)));
        assert!(td.model_description_xml().contains("pump1_on"));
        assert!(!th.model_description_xml().contains("pump1_on"));
    }

    #[test]
    fn a_variable_of_an_unknown_model_is_refused() {
        let bad = TABLE.replacen(
            "models = [\"HydrostaticTransmission\"]",
            "models = [\"NoSuchModel\"]",
            1,
        );
        assert!(VariableTable::parse(&bad)
            .unwrap_err()
            .contains("NoSuchModel"));
    }

    #[test]
    fn undeclared_units_are_refused() {
        let bad = TABLE.replacen("unit = \"N.m\"", "unit = \"furlong\"", 1);
        assert!(VariableTable::parse(&bad).unwrap_err().contains("furlong"));
    }
}
