//! The variable table of `modelDescription/variables.toml` is the only
//! hand-written description of the FMUs' interfaces. This crate reads it
//! ([`parse`]) and writes everything derived from it: the Rust constants and
//! structs the models and the FMI layer use ([`rust`], through `build.rs`),
//! `modelDescription.xml` through the `fmi-schema` crate's typed FMI 2.0
//! structs ([`xml`]), and the documentation's HTML ([`html`], through
//! `cargo xtask fmu`).

use std::collections::BTreeMap;

// Shared with the generated Rust, so both sides name the kinds alike.
include!("kinds.rs");

pub mod html;
pub mod parse;
pub mod rust;
pub mod xml;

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
    /// The magnitude the value is of (FMI's `nominal`): every continuous
    /// state has one, and the integrators and importers scale their
    /// absolute tolerances by it.
    pub nominal: Option<f64>,
    pub depends: Vec<String>,
    /// At initialisation, the inputs and parameters this output's or
    /// state's initial value depends on (`initial_depends`); None, as FMI
    /// reads a missing list: every one of them.
    pub initial_depends: Option<Vec<String>>,
    /// For a state derivative: the state it is the derivative of.
    pub derivative_of: Option<String>,
    pub description: String,
    /// The model identifiers that have this variable.
    pub models: Vec<String>,
    /// The physics its models run (`parse::family`): the module of the
    /// generated Rust its field lives in.
    pub family: String,
    /// Per-model start values and descriptions (`start_for`, `description_for`).
    pub start_for: BTreeMap<String, f64>,
    pub description_for: BTreeMap<String, String>,
}

impl Variable {
    /// The Rust field name: the variable name with `(` turned into `_` and
    /// anything else that is not an identifier character dropped ("der(p)"
    /// becomes "der_p").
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
    pub kind: ModelKind,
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
    /// The FMU offers Model Exchange beside Co-Simulation.
    pub model_exchange: bool,
    pub can_interpolate_inputs: bool,
    pub max_output_derivative_order: u32,
    /// Its Real outputs and locals change only at samples and hold between
    /// them: variability "discrete".
    pub sampled_outputs: bool,
    pub log_categories: Vec<(String, String)>,
    /// The Markdown pages (paths from the repository's root) that make the
    /// model's own part of its documentation/index.html.
    pub docs: Vec<String>,
}

/// The parsed table: every model, or one model's view after
/// [`VariableTable::for_model`].
#[derive(Clone, Debug)]
pub struct VariableTable {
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

pub(crate) fn guid_of(text: &str) -> String {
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
        parse::parse(text)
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
                // A dependency on a variable this model lacks is dropped.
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

    /// Bit i: model `models[i]` has `v`.
    fn model_mask(&self, v: &Variable) -> u32 {
        self.models
            .iter()
            .enumerate()
            .filter(|(_, m)| v.models.contains(&m.model_identifier))
            .fold(0, |acc, (i, _)| acc | 1 << i)
    }

    /// The 1-based index of a variable in this table (ModelStructure's
    /// references are indices, not value references).
    fn index_of(&self, name: &str) -> usize {
        self.variables.iter().position(|v| v.name == name).unwrap() + 1
    }

    /// The state derivatives of this table, in state-vector order, with
    /// their states.
    pub fn derivatives(&self) -> Vec<(&Variable, &Variable)> {
        self.variables
            .iter()
            .filter_map(|d| {
                let s = d.derivative_of.as_ref()?;
                Some((self.variables.iter().find(|v| &v.name == s)?, d))
            })
            .collect()
    }

    pub fn model_description_xml(&self) -> String {
        xml::model_description_xml(self)
    }

    pub fn rust_source(&self) -> String {
        rust::rust_source(self)
    }

    pub fn html_variable_table(&self) -> String {
        html::variable_table(self)
    }

    /// The released variables (`released_vrs.txt`: a name and a value
    /// reference a line) that are gone or have another value reference.
    pub fn released_mismatches(&self, released: &str) -> Vec<String> {
        released
            .lines()
            .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
            .filter_map(|line| {
                let Some((name, vr)) = line.trim().rsplit_once(' ') else {
                    return Some(format!("unreadable line {line:?}"));
                };
                let vr: u32 = match vr.parse() {
                    Ok(v) => v,
                    Err(_) => return Some(format!("unreadable line {line:?}")),
                };
                // (A name may be in several physics, each with its own
                // value reference.)
                let named: Vec<&Variable> =
                    self.variables.iter().filter(|v| v.name == name).collect();
                match named.first() {
                    None => Some(format!("released variable {name} is gone")),
                    Some(v) if !named.iter().any(|v| v.vr == vr) => Some(format!(
                        "{name} moved from value reference {vr} to {}",
                        v.vr
                    )),
                    Some(_) => None,
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TABLE: &str = include_str!("../../variables.toml");
    const RELEASED: &str = include_str!("../../released_vrs.txt");

    #[test]
    fn the_table_parses_and_references_are_unique() {
        let t = VariableTable::parse(TABLE).unwrap();
        let mut vrs: Vec<u32> = t.variables.iter().map(|v| v.vr).collect();
        vrs.sort_unstable();
        vrs.dedup();
        assert_eq!(vrs.len(), t.variables.len());
    }

    /// Importers and saved FMU states know variables by value reference:
    /// a released one must keep its number (and stay a variable).
    #[test]
    fn released_value_references_never_change() {
        let t = VariableTable::parse(TABLE).unwrap();
        assert_eq!(t.released_mismatches(RELEASED), Vec::<String>::new());
        assert!(RELEASED.lines().filter(|l| !l.starts_with('#')).count() >= 64);
    }

    #[test]
    fn a_moved_or_dropped_value_reference_is_caught() {
        // The check above must be able to fail.
        let moved = TABLE.replacen(
            "name = \"pump_pressure\"\nvr = 9",
            "name = \"pump_pressure\"\nvr = 999",
            1,
        );
        assert_ne!(moved, TABLE);
        let t = VariableTable::parse(&moved).unwrap();
        assert_eq!(
            t.released_mismatches(RELEASED),
            ["pump_pressure moved from value reference 9 to 999"]
        );
        let renamed = TABLE.replacen("name = \"pump_pressure\"", "name = \"line_pressure\"", 1);
        let renamed = renamed.replace("\"pump_pressure\"]", "\"line_pressure\"]");
        let renamed = renamed.replace("\"pump_pressure\",", "\"line_pressure\",");
        let renamed = renamed.replace(
            "derivative_of = \"pump_pressure\"",
            "derivative_of = \"line_pressure\"",
        );
        let t = VariableTable::parse(&renamed).unwrap();
        assert!(t
            .released_mismatches(RELEASED)
            .contains(&"released variable pump_pressure is gone".to_owned()));
    }

    #[test]
    fn a_missing_or_duplicate_value_reference_is_refused() {
        let missing = TABLE.replacen("vr = 9\n", "", 1);
        assert!(VariableTable::parse(&missing)
            .unwrap_err()
            .contains("explicit `vr`"));
        let twice = TABLE.replacen("vr = 9\n", "vr = 10\n", 1);
        assert!(VariableTable::parse(&twice)
            .unwrap_err()
            .contains("already"));
    }

    #[test]
    fn every_state_needs_a_positive_nominal() {
        // pump_pressure (vr 9) is the first state.
        let at = "vr = 9\ncausality = \"output\"\ntype = \"Real\"\nnominal = 1e7\n";
        assert!(TABLE.contains(at));
        let missing = TABLE.replacen(at, &at.replace("nominal = 1e7\n", ""), 1);
        let e = VariableTable::parse(&missing).unwrap_err();
        assert!(e.contains("pump_pressure: a state needs a nominal"), "{e}");
        let negative = TABLE.replacen(at, &at.replace("1e7", "-1e7"), 1);
        let e = VariableTable::parse(&negative).unwrap_err();
        assert!(e.contains("nominal must be a positive Real"), "{e}");
    }

    #[test]
    fn initial_dependencies_must_be_inputs_or_parameters_of_an_initial_unknown() {
        let at = "initial_depends = []\n";
        assert!(TABLE.contains(at));
        let on_input = TABLE.replacen(
            at,
            "initial_depends = [\"pump_speed\", \"bulk_modulus\"]\n",
            1,
        );
        VariableTable::parse(&on_input).unwrap();
        let on_state = TABLE.replacen(at, "initial_depends = [\"pump_pressure\"]\n", 1);
        let e = VariableTable::parse(&on_state).unwrap_err();
        assert!(e.contains("neither an input nor a parameter"), "{e}");
        let on_parameter = TABLE.replacen(
            "name = \"bulk_modulus\"\n",
            "name = \"bulk_modulus\"\ninitial_depends = []\n",
            1,
        );
        assert_ne!(on_parameter, TABLE);
        let e = VariableTable::parse(&on_parameter).unwrap_err();
        assert!(e.contains("is for an initial unknown"), "{e}");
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

    #[test]
    fn an_unknown_pump_or_kind_is_refused() {
        let bad = TABLE.replacen("pump = \"switched\"", "pump = \"screw\"", 1);
        assert!(VariableTable::parse(&bad).unwrap_err().contains("screw"));
        let bad = TABLE.replacen("kind = \"transmission\"", "kind = \"gearbox\"", 1);
        assert!(VariableTable::parse(&bad).unwrap_err().contains("gearbox"));
    }
}
