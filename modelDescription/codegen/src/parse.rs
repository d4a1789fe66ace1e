//! Reading `variables.toml` into a checked [`VariableTable`].

use crate::{Causality, ModelInfo, ModelKind, PumpKind, Unit, VarType, Variable, VariableTable};
use std::collections::BTreeMap;
use toml::{Table, Value};

fn req_str(t: &Table, key: &str, ctx: &str) -> Result<String, String> {
    t.get(key)
        .and_then(Value::as_str)
        .map(str::to_owned)
        .ok_or_else(|| format!("{ctx}: missing string field `{key}`"))
}

fn opt_str(t: &Table, key: &str) -> Option<String> {
    t.get(key).and_then(Value::as_str).map(str::to_owned)
}

pub(crate) fn as_f64(v: &Value) -> Option<f64> {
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

fn req_bool(t: &Table, key: &str, ctx: &str) -> Result<bool, String> {
    t.get(key)
        .and_then(Value::as_bool)
        .ok_or_else(|| format!("{ctx}: missing Boolean field `{key}`"))
}

fn kind_of(mm: &Table, ctx: &str) -> Result<ModelKind, String> {
    Ok(match req_str(mm, "kind", ctx)?.as_str() {
        "transmission" => ModelKind::Transmission(match req_str(mm, "pump", ctx)?.as_str() {
            "switched" => PumpKind::Switched,
            "variable" => PumpKind::Variable,
            p => return Err(format!("{ctx}: unknown pump {p} (switched, variable)")),
        }),
        "drivetrain" => ModelKind::Drivetrain,
        "drive_controller" => ModelKind::DriveController,
        k => {
            return Err(format!(
                "{ctx}: unknown kind {k} (transmission, drivetrain, drive_controller)"
            ))
        }
    })
}

/// The family a kind's generated structs live in: both transmissions
/// share one physics and one set of structs.
pub fn family(kind: ModelKind) -> &'static str {
    match kind {
        ModelKind::Transmission(_) => "transmission",
        ModelKind::Drivetrain => "drivetrain",
        ModelKind::DriveController => "drive_controller",
    }
}

fn family_name(s: &str) -> Option<&'static str> {
    ["transmission", "drivetrain", "drive_controller"]
        .into_iter()
        .find(|f| *f == s)
}

fn log_categories(m: &Table) -> Result<Vec<(String, String)>, String> {
    m.get("log_categories")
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
        .collect()
}

fn models(root: &Table, shared: &Table) -> Result<Vec<ModelInfo>, String> {
    let log_categories = log_categories(shared)?;
    let mut models: Vec<ModelInfo> = Vec::new();
    for mm in root
        .get("model")
        .and_then(Value::as_array)
        .ok_or("variables.toml: no [[model]]")?
    {
        let mm = mm.as_table().ok_or("[[model]] must be a table")?;
        // A model's own key wins over the shared one in [fmu].
        let s =
            |key: &str| req_str(mm, key, "[[model]]").or_else(|_| req_str(shared, key, "[fmu]"));
        let f =
            |key: &str| req_f64(mm, key, "[[model]]").or_else(|_| req_f64(shared, key, "[fmu]"));
        let b =
            |key: &str| req_bool(mm, key, "[[model]]").or_else(|_| req_bool(shared, key, "[fmu]"));
        let identifier = s("model_identifier")?;
        let info = ModelInfo {
            kind: kind_of(mm, &format!("model {identifier}"))?,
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
            model_exchange: b("model_exchange")?,
            can_interpolate_inputs: b("can_interpolate_inputs")?,
            max_output_derivative_order: f("max_output_derivative_order")? as u32,
            sampled_outputs: b("sampled_outputs")?,
            log_categories: log_categories.clone(),
            docs: mm
                .get("docs")
                .and_then(Value::as_array)
                .and_then(|a| a.iter().map(|d| d.as_str().map(str::to_owned)).collect())
                .ok_or(format!(
                    "model {identifier}: docs must list its Markdown pages"
                ))?,
            model_identifier: identifier,
        };
        if models
            .iter()
            .any(|o| o.model_identifier == info.model_identifier)
        {
            return Err(format!("model {} defined twice", info.model_identifier));
        }
        models.push(info);
    }
    if models.is_empty() || models.len() > 32 {
        return Err("variables.toml: between 1 and 32 [[model]] entries".to_owned());
    }
    Ok(models)
}

fn units(root: &Table) -> Result<Vec<Unit>, String> {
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
    Ok(units)
}

fn is_ident(n: &str) -> bool {
    !n.is_empty()
        && n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !n.starts_with(|c: char| c.is_ascii_digit())
}

/// One `[[variable]]`, checked on its own.
fn variable(
    v: &Table,
    models: &[ModelInfo],
    units: &[Unit],
    seen: &[Variable],
) -> Result<Variable, String> {
    let name = req_str(v, "name", "[[variable]]")?;
    let ctx = format!("variable {name}");
    let is_der =
        name.starts_with("der(") && name.ends_with(')') && is_ident(&name[4..name.len() - 1]);
    if !is_ident(&name) && !is_der {
        return Err(format!(
            "{ctx}: names must be identifiers or der(identifier)"
        ));
    }
    let vr = v
        .get("vr")
        .and_then(Value::as_integer)
        .filter(|&n| (0..=u32::MAX as i64).contains(&n))
        .ok_or(format!("{ctx}: needs an explicit `vr` (a value reference)"))? as u32;
    // (The generated lookup is a table indexed by value reference.)
    if vr > 60_000 {
        return Err(format!("{ctx}: value references are at most 60000"));
    }
    if let Some(o) = seen.iter().find(|o| o.vr == vr) {
        return Err(format!(
            "{ctx}: value reference {vr} is already {}'s",
            o.name
        ));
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
                    .ok_or(format!("{ctx}: start must be an integer"))? as f64,
            ),
            None,
        ),
        (VarType::Boolean, Some(s)) => (None, Some(s.as_bool().ok_or(format!("{ctx}: start"))?)),
        (_, None) => (None, None),
    };
    let has_start = start_real.is_some() || start_bool.is_some();
    let computed = matches!(causality, Causality::Output | Causality::Local);
    if computed == has_start {
        return Err(format!(
            "{ctx}: inputs and parameters need a start value, outputs and locals (calculated) must not have one"
        ));
    }
    let names = |key: &str| {
        v.get(key).and_then(Value::as_array).map(|a| {
            a.iter()
                .filter_map(Value::as_str)
                .map(str::to_owned)
                .collect::<Vec<_>>()
        })
    };
    let depends = names("depends").unwrap_or_default();
    let initial_depends = names("initial_depends");
    let positive = match opt_str(v, "check").as_deref() {
        None => false,
        Some("positive") => true,
        Some(c) => return Err(format!("{ctx}: unknown check {c}")),
    };
    let min = v.get("min").and_then(as_f64);
    let max = v.get("max").and_then(as_f64);
    let in_range = |s: f64| !(min.is_some_and(|lo| s < lo) || max.is_some_and(|hi| s > hi));
    if start_real.is_some_and(|s| !in_range(s)) {
        return Err(format!("{ctx}: start outside [min, max]"));
    }
    let nominal = match v.get("nominal") {
        None => None,
        Some(n) => match as_f64(n) {
            Some(n) if n.is_finite() && n > 0.0 && var_type == VarType::Real && in_range(n) => {
                Some(n)
            }
            _ => {
                return Err(format!(
                    "{ctx}: nominal must be a positive Real within [min, max]"
                ))
            }
        },
    };
    let model_ids: Vec<&str> = models.iter().map(|m| m.model_identifier.as_str()).collect();
    let vmodels: Vec<String> = match (v.get("models"), opt_str(v, "kind")) {
        (Some(_), Some(_)) => return Err(format!("{ctx}: give `models` or `kind`, not both")),
        (Some(a), None) => {
            let list: Vec<String> = a
                .as_array()
                .ok_or(format!("{ctx}: models must be a list"))?
                .iter()
                .map(|x| x.as_str().map(str::to_owned))
                .collect::<Option<_>>()
                .ok_or(format!("{ctx}: models must be a list of identifiers"))?;
            if let Some(bad) = list.iter().find(|x| !model_ids.contains(&x.as_str())) {
                return Err(format!("{ctx}: unknown model {bad}"));
            }
            list
        }
        (None, kind) => {
            let fam = match kind {
                Some(k) => family_name(&k).ok_or(format!("{ctx}: unknown kind {k}"))?,
                None => crate::parse::family(models[0].kind),
            };
            models
                .iter()
                .filter(|m| family(m.kind) == fam)
                .map(|m| m.model_identifier.clone())
                .collect()
        }
    };
    if vmodels.is_empty() {
        return Err(format!("{ctx}: belongs to no model"));
    }
    let fams: Vec<&str> = models
        .iter()
        .filter(|m| vmodels.contains(&m.model_identifier))
        .map(|m| family(m.kind))
        .collect();
    if fams.iter().any(|f| *f != fams[0]) {
        return Err(format!("{ctx}: its models run different physics"));
    }
    // `start_for` / `description_for`: tables keyed by the models that
    // have the variable.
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
        if start_real.is_none() || !in_range(x) {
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
    // Names are unique in each physics (its generated structs' fields);
    // two physics may both have, say, solver_steps.
    if seen.iter().any(|o| o.name == name && o.family == fams[0]) {
        return Err(format!("{ctx}: defined twice"));
    }
    Ok(Variable {
        family: fams[0].to_owned(),
        models: vmodels,
        start_for,
        description_for,
        name,
        vr,
        causality,
        var_type,
        unit,
        display_unit,
        start_real,
        start_bool,
        min,
        max,
        positive,
        nominal,
        depends,
        initial_depends,
        derivative_of: opt_str(v, "derivative_of"),
        description: req_str(v, "description", &ctx)?,
    })
}

/// Checks between variables: derivatives and dependencies.
fn cross_check(variables: &[Variable]) -> Result<(), String> {
    for v in variables {
        if let Some(st) = &v.derivative_of {
            match variables
                .iter()
                .find(|o| &o.name == st && o.family == v.family)
            {
                Some(o) if o.var_type == VarType::Real && o.derivative_of.is_none() => {
                    if let Some(m) = v.models.iter().find(|m| !o.models.contains(m)) {
                        return Err(format!(
                            "variable {}: refers to {st}, which model {m} lacks",
                            v.name
                        ));
                    }
                    if o.nominal.is_none() {
                        return Err(format!("variable {st}: a state needs a nominal"));
                    }
                }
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
        if let Some(initial) = &v.initial_depends {
            let state = variables
                .iter()
                .any(|s| s.family == v.family && s.derivative_of.as_deref() == Some(&v.name));
            if !(v.causality == Causality::Output || state || v.derivative_of.is_some()) {
                return Err(format!(
                    "variable {}: initial_depends is for an initial unknown (an output, a state or its derivative)",
                    v.name
                ));
            }
            for d in initial {
                match variables.iter().find(|o| &o.name == d && o.family == v.family) {
                    Some(o) if matches!(o.causality, Causality::Input | Causality::Parameter) => {}
                    _ => {
                        return Err(format!(
                            "variable {}: its initial value depends on {d}, which is neither an input nor a parameter of its physics",
                            v.name
                        ))
                    }
                }
            }
        }
        for d in &v.depends {
            match variables.iter().find(|o| &o.name == d && o.family == v.family) {
                Some(o)
                    if o.causality == Causality::Input
                        || variables.iter().any(|s| {
                            s.family == v.family && s.derivative_of.as_deref() == Some(d)
                        }) => {}
                _ => {
                    return Err(format!(
                        "variable {}: depends on {d}, which is neither an input nor a state of its physics",
                        v.name
                    ))
                }
            }
        }
    }
    Ok(())
}

pub fn parse(text: &str) -> Result<VariableTable, String> {
    let root: Table = text.parse().map_err(|e| format!("variables.toml: {e}"))?;
    let shared = root
        .get("fmu")
        .and_then(Value::as_table)
        .ok_or("variables.toml: missing [fmu]")?;
    let models = models(&root, shared)?;
    let units = units(&root)?;
    let mut variables: Vec<Variable> = Vec::new();
    for v in root
        .get("variable")
        .and_then(Value::as_array)
        .ok_or("variables.toml: no [[variable]]")?
    {
        let v = v.as_table().ok_or("[[variable]] must be a table")?;
        let var = variable(v, &models, &units, &variables)?;
        variables.push(var);
    }
    cross_check(&variables)?;
    Ok(VariableTable {
        model: models[0].clone(),
        guid: crate::guid_of(&format!("{}\n{text}", models[0].model_identifier)),
        models,
        source: text.to_owned(),
        units,
        variables,
    })
}
