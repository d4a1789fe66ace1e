//! modelDescription.xml, written through the `fmi-schema` crate's typed
//! FMI 2.0 structs.
//!
//! That crate's `ScalarVariable` carries no unit, display unit, bounds or
//! nominal on its `<Real>` element, so every distinct set of them becomes a
//! `SimpleType` of `TypeDefinitions` that the variable names as its
//! `declaredType`: FMI 2.0 (section 2.2.3) takes the type's attributes
//! for the variable's.

use crate::{Causality, VarType, Variable, VariableTable};
use fmi_schema::fmi2 as md;

/// The declared type's attributes: unit, display unit, min, max, nominal.
type TypeKey = (
    String,
    Option<String>,
    Option<f64>,
    Option<f64>,
    Option<f64>,
);

fn type_key(v: &Variable) -> Option<TypeKey> {
    match v.var_type {
        VarType::Real => Some((
            v.unit.clone()?,
            v.display_unit.clone(),
            v.min,
            v.max,
            v.nominal,
        )),
        VarType::Integer if v.min.is_some() || v.max.is_some() => {
            Some(("Integer".to_owned(), None, v.min, v.max, None))
        }
        _ => None,
    }
}

/// A readable, unique name for a declared type: "Pa [bar]",
/// "rad/s [rpm] >= 0", "1 in [0, 1]", "J [kJ], nominal 1e4".
fn type_name(k: &TypeKey) -> String {
    let (unit, display, min, max, nominal) = k;
    let mut n = unit.clone();
    if let Some(d) = display {
        n.push_str(&format!(" [{d}]"));
    }
    match (min, max) {
        (Some(lo), Some(hi)) => n.push_str(&format!(" in [{lo}, {hi}]")),
        (Some(lo), None) => n.push_str(&format!(" >= {lo}")),
        (None, Some(hi)) => n.push_str(&format!(" <= {hi}")),
        (None, None) => {}
    }
    if let Some(m) = nominal {
        n.push_str(&format!(", nominal {m:e}"));
    }
    n
}

/// The distinct declared types of a table's variables, in order of use.
fn type_keys(t: &VariableTable) -> Vec<TypeKey> {
    let mut keys: Vec<TypeKey> = Vec::new();
    for k in t.variables.iter().filter_map(type_key) {
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    keys
}

fn simple_type(k: &TypeKey) -> md::SimpleType {
    let (unit, display_unit, min, max, nominal) = k.clone();
    let elem = if unit == "Integer" {
        md::SimpleTypeElement::Integer(md::IntegerAttributes {
            min,
            max,
            ..Default::default()
        })
    } else {
        md::SimpleTypeElement::Real(md::RealAttributes {
            unit: Some(unit),
            display_unit,
            min,
            max,
            nominal,
            ..Default::default()
        })
    };
    md::SimpleType {
        name: type_name(k),
        description: None,
        elem,
    }
}

fn scalar_variable(t: &VariableTable, v: &Variable) -> md::ScalarVariable {
    let (causality, variability) = match (v.causality, v.var_type) {
        (Causality::Parameter, _) => (md::Causality::Parameter, md::Variability::Fixed),
        (Causality::Input, VarType::Real) => (md::Causality::Input, md::Variability::Continuous),
        (Causality::Input, _) => (md::Causality::Input, md::Variability::Discrete),
        (Causality::Output, VarType::Real) if !t.model.sampled_outputs => {
            (md::Causality::Output, md::Variability::Continuous)
        }
        (Causality::Output, _) => (md::Causality::Output, md::Variability::Discrete),
        (Causality::Local, VarType::Real) if !t.model.sampled_outputs => {
            (md::Causality::Local, md::Variability::Continuous)
        }
        (Causality::Local, _) => (md::Causality::Local, md::Variability::Discrete),
    };
    let initial = match v.causality {
        Causality::Parameter => Some(md::Initial::Exact),
        Causality::Output | Causality::Local => Some(md::Initial::Calculated),
        Causality::Input => None,
    };
    let declared_type = type_key(v).as_ref().map(type_name);
    let elem = match v.var_type {
        VarType::Real => md::ScalarVariableElement::Real(md::Real {
            declared_type,
            start: v.start_real,
            derivative: v.derivative_of.as_ref().map(|s| t.index_of(s) as u32),
            reinit: None,
        }),
        VarType::Integer => md::ScalarVariableElement::Integer(md::Integer {
            declared_type,
            start: v.start_real.map(|s| s as i32),
        }),
        VarType::Boolean => md::ScalarVariableElement::Boolean(md::Boolean {
            declared_type: None,
            start: v.start_bool,
        }),
    };
    md::ScalarVariable {
        name: v.name.clone(),
        value_reference: v.vr,
        description: Some(v.description.clone()),
        causality,
        variability: Some(variability),
        initial,
        elem,
    }
}

fn unknown(t: &VariableTable, v: &Variable) -> md::Fmi2VariableDependency {
    let mut deps: Vec<u32> = v.depends.iter().map(|d| t.index_of(d) as u32).collect();
    deps.sort_unstable();
    md::Fmi2VariableDependency {
        index: t.index_of(&v.name) as u32,
        dependencies_kind: deps
            .iter()
            .map(|_| md::DependenciesKind::Dependent)
            .collect(),
        dependencies: deps,
    }
}

/// The InitialUnknown of the variable at `index`: its `initial_depends`,
/// or no list (every input and parameter).
fn initial_unknown(t: &VariableTable, index: u32) -> md::Fmi2VariableDependency {
    let v = &t.variables[index as usize - 1];
    let mut deps: Vec<u32> = v
        .initial_depends
        .iter()
        .flatten()
        .map(|d| t.index_of(d) as u32)
        .collect();
    deps.sort_unstable();
    md::Fmi2VariableDependency {
        index,
        dependencies_kind: deps
            .iter()
            .map(|_| md::DependenciesKind::Dependent)
            .collect(),
        dependencies: deps,
    }
}

/// The units this model's variables use (the table declares those of all
/// the models).
fn units(t: &VariableTable) -> Vec<md::Fmi2Unit> {
    t.units
        .iter()
        .filter(|u| t.variables.iter().any(|v| v.unit.as_ref() == Some(&u.name)))
        .map(|u| md::Fmi2Unit {
            name: u.name.clone(),
            base_unit: u.base.as_ref().map(|b| {
                let e = |k: &str| b.get(k).map(|&x| x as i32);
                md::BaseUnit {
                    kg: e("kg"),
                    m: e("m"),
                    s: e("s"),
                    a: e("A"),
                    k: e("K"),
                    mol: e("mol"),
                    cd: e("cd"),
                    rad: e("rad"),
                    factor: None,
                    offset: None,
                }
            }),
            display_unit: u
                .display
                .iter()
                .map(|(n, f)| md::DisplayUnit {
                    name: n.clone(),
                    factor: Some(*f),
                    offset: None,
                    inverse: None,
                })
                .collect(),
        })
        .collect()
}

/// The typed model description of one model's table.
pub fn model_description(t: &VariableTable) -> md::Fmi2ModelDescription {
    let m = &t.model;
    let types = type_keys(t);
    let outputs: Vec<&Variable> = t
        .variables
        .iter()
        .filter(|v| v.causality == Causality::Output)
        .collect();
    let derivatives = t.derivatives();
    // At initialisation an unknown depends on every input and parameter
    // (the paper's p_p(0) does) unless the table says on which.
    let mut initial: Vec<u32> = outputs.iter().map(|v| t.index_of(&v.name) as u32).collect();
    for (s, d) in &derivatives {
        initial.push(t.index_of(&d.name) as u32);
        initial.push(t.index_of(&s.name) as u32);
    }
    initial.sort_unstable();
    initial.dedup();
    md::Fmi2ModelDescription {
        fmi_version: "2.0".into(),
        model_name: m.model_name.clone(),
        guid: t.guid.clone(),
        description: Some(m.description.clone()),
        author: Some(m.author.clone()),
        version: Some(m.version.clone()),
        license: Some(m.license.clone()),
        generation_tool: Some(m.generation_tool.clone()),
        variable_naming_convention: Some("flat".into()),
        number_of_event_indicators: Some(m.event_indicators),
        model_exchange: m.model_exchange.then(|| md::ModelExchange {
            model_identifier: m.model_identifier.clone(),
            needs_execution_tool: Some(false),
            completed_integrator_step_not_needed: Some(false),
            can_be_instantiated_only_once_per_process: Some(false),
            can_not_use_memory_management_functions: Some(true),
            can_get_and_set_fmu_state: Some(true),
            can_serialize_fmu_state: Some(true),
            provides_directional_derivative: Some(true),
            source_files: None,
        }),
        co_simulation: Some(md::CoSimulation {
            model_identifier: m.model_identifier.clone(),
            needs_execution_tool: Some(false),
            can_handle_variable_communication_step_size: Some(true),
            can_interpolate_inputs: Some(m.can_interpolate_inputs),
            max_output_derivative_order: Some(m.max_output_derivative_order),
            can_run_asynchronuously: Some(false),
            can_be_instantiated_only_once_per_process: Some(false),
            can_not_use_memory_management_functions: Some(true),
            can_get_and_set_fmu_state: Some(true),
            can_serialize_fmu_state: Some(true),
            provides_directional_derivative: Some(m.model_exchange),
            source_files: None,
        }),
        log_categories: Some(md::LogCategories {
            categories: m
                .log_categories
                .iter()
                .map(|(n, d)| md::Category {
                    name: n.clone(),
                    description: Some(d.clone()),
                })
                .collect(),
        }),
        default_experiment: Some(md::DefaultExperiment {
            start_time: Some(m.default_start),
            stop_time: Some(m.default_stop),
            // A model without continuous states has no integrator for a
            // tolerance to steer (the sampled controller).
            tolerance: (!derivatives.is_empty()).then_some(m.default_tolerance),
            step_size: Some(m.default_step),
        }),
        unit_definitions: Some(md::UnitDefinitions { units: units(t) }),
        type_definitions: (!types.is_empty()).then(|| md::TypeDefinitions {
            types: types.iter().map(simple_type).collect(),
        }),
        model_variables: md::ModelVariables {
            variables: t.variables.iter().map(|v| scalar_variable(t, v)).collect(),
        },
        model_structure: md::ModelStructure {
            outputs: md::Outputs {
                unknowns: outputs.iter().map(|v| unknown(t, v)).collect(),
            },
            derivatives: md::Derivatives {
                unknowns: derivatives.iter().map(|(_, d)| unknown(t, d)).collect(),
            },
            initial_unknowns: md::InitialUnknowns {
                unknowns: initial
                    .into_iter()
                    .map(|index| initial_unknown(t, index))
                    .collect(),
            },
        },
        ..Default::default()
    }
}

/// The text of modelDescription.xml.
///
/// Three things fmi-schema 0.8 writes otherwise than FMI 2.0 wants are set
/// right here:
/// - it writes `LogCategories` and `DefaultExperiment` before
///   `UnitDefinitions` and `TypeDefinitions`, which the schema
///   (fmi2ModelDescription.xsd) does not allow: they are written as
///   fragments of their own and put before `ModelVariables`, where the
///   schema has them;
/// - it leaves out an empty `dependencies` list, and FMI 2.0 reads a
///   missing one as "depends on every known": an output that depends on
///   nothing (the solver's counters), or an initial unknown whose start
///   depends on nothing (w_s(0) = 0), gets its `dependencies=""` back;
/// - it writes an empty list of ModelStructure (`<Derivatives/>` of a
///   model without states), which the schema does not allow: an empty one
///   is left out, as the schema has it.
pub fn model_description_xml(t: &VariableTable) -> String {
    let mut md = model_description(t);
    let log_categories = md.log_categories.take();
    let default_experiment = md.default_experiment.take();
    let xml = fmi_schema::serialize(&md, false).expect("the model description serializes");
    let mut late = String::new();
    if let Some(lc) = &log_categories {
        late.push_str(&fmi_schema::serialize(lc, true).expect("log categories serialize"));
    }
    if let Some(de) = &default_experiment {
        late.push_str(&fmi_schema::serialize(de, true).expect("default experiment serializes"));
    }
    let at = xml
        .find("<ModelVariables")
        .expect("the description has its variables");
    let mut xml = format!("{}{late}{}", &xml[..at], &xml[at..]);
    for empty in ["<Outputs/>", "<Derivatives/>", "<InitialUnknowns/>"] {
        xml = xml.replace(empty, "");
    }
    for (open, close, list) in [
        ("<Outputs>", "</Outputs>", Some(Causality::Output)),
        ("<Derivatives>", "</Derivatives>", Some(Causality::Local)),
        ("<InitialUnknowns>", "</InitialUnknowns>", None),
    ] {
        let (Some(a), Some(b)) = (xml.find(open), xml.find(close)) else {
            continue;
        };
        let mut section = xml[a..b].to_owned();
        for v in t.variables.iter().filter(|v| match list {
            Some(c) => {
                v.causality == c
                    && v.depends.is_empty()
                    && (c == Causality::Output || v.derivative_of.is_some())
            }
            None => v.initial_depends.as_ref().is_some_and(|d| d.is_empty()),
        }) {
            let i = t.index_of(&v.name);
            section = section.replace(
                &format!(r#"<Unknown index="{i}"/>"#),
                &format!(r#"<Unknown index="{i}" dependencies="" dependenciesKind=""/>"#),
            );
        }
        xml.replace_range(a..b, &section);
    }
    xml
}

#[cfg(test)]
mod tests {
    use super::*;
    use fmi_schema::traits::FmiModelDescription;

    const TABLE: &str = include_str!("../../variables.toml");

    /// What is written reads back, through the same crate, as the table says.
    #[test]
    fn the_xml_reads_back_with_fmi_schema() {
        let all = VariableTable::parse(TABLE).unwrap();
        for t in all.per_model() {
            let xml = model_description_xml(&t);
            let back = md::Fmi2ModelDescription::deserialize(&xml).unwrap();
            assert_eq!(back.guid, t.guid);
            assert_eq!(back.model_name, t.model.model_name);
            assert_eq!(back.num_variables(), t.variables.len());
            assert_eq!(back.num_states(), t.derivatives().len());
            assert_eq!(
                back.num_event_indicators(),
                t.model.event_indicators as usize
            );
            let types = back.type_definitions.as_ref().unwrap();
            for v in &t.variables {
                let sv = back.model_variable_by_name(&v.name).unwrap();
                assert_eq!(sv.value_reference, v.vr, "{}", v.name);
                if let md::ScalarVariableElement::Real(r) = &sv.elem {
                    assert_eq!(r.start, v.start_real, "{}", v.name);
                    let ty = types
                        .types
                        .iter()
                        .find(|s| Some(&s.name) == r.declared_type.as_ref())
                        .unwrap();
                    let md::SimpleTypeElement::Real(a) = &ty.elem else {
                        panic!("{}: not a Real type", v.name)
                    };
                    assert_eq!(a.unit, v.unit, "{}", v.name);
                    assert_eq!(a.display_unit, v.display_unit, "{}", v.name);
                    assert_eq!((a.min, a.max), (v.min, v.max), "{}", v.name);
                    assert_eq!(a.nominal, v.nominal, "{}", v.name);
                }
            }
            assert_eq!(back.log_categories.as_ref().unwrap().categories.len(), 5);
            // An output that depends on nothing says so.
            let free = t
                .variables
                .iter()
                .find(|v| v.causality == Causality::Output && v.depends.is_empty())
                .unwrap();
            let i = t.index_of(&free.name);
            assert!(xml.contains(&format!(r#"<Unknown index="{i}" dependencies="""#)));
            // The initial unknowns: those the table lists knowns for have
            // them (an empty list written as such), the others none.
            let initial = &xml[xml.find("<InitialUnknowns>").unwrap()..];
            for v in &t.variables {
                let i = t.index_of(&v.name);
                match &v.initial_depends {
                    Some(d) if d.is_empty() => assert!(
                        initial.contains(&format!(r#"<Unknown index="{i}" dependencies="""#)),
                        "{}",
                        v.name
                    ),
                    Some(_) => {
                        assert!(initial.contains(&format!(r#"<Unknown index="{i}" dependencies="#)))
                    }
                    None => assert!(!initial.contains(&format!(r#"<Unknown index="{i}" d"#))),
                }
            }
            let de = back.default_experiment.as_ref().unwrap();
            let integrates = !t.derivatives().is_empty();
            assert_eq!(
                de.tolerance,
                integrates.then_some(t.model.default_tolerance)
            );
            let cs = back.co_simulation.as_ref().unwrap();
            assert_eq!(cs.model_identifier, t.model.model_identifier);
            assert_eq!(back.model_exchange.is_some(), t.model.model_exchange);
        }
    }
}
