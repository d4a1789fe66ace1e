//! The HTML of each FMU's `documentation/index.html`: its variable table,
//! and the project's Markdown pages (docs/) rendered for it.

use crate::{Causality, VarType, VariableTable};
use std::fmt::Write as _;

/// `s` with HTML's special characters escaped.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// An HTML table of every variable of one model.
pub fn variable_table(t: &VariableTable) -> String {
    let mut h = String::new();
    for (title, c) in [
        ("Inputs", Causality::Input),
        ("Outputs", Causality::Output),
        ("Parameters", Causality::Parameter),
        ("States and derivatives (locals)", Causality::Local),
    ] {
        let rows: Vec<_> = t.variables.iter().filter(|v| v.causality == c).collect();
        if rows.is_empty() {
            continue;
        }
        let _ = writeln!(h, "<h3>{title}</h3>");
        let _ = writeln!(
            h,
            "<table>\n<tr><th>name</th><th>vr</th><th>type</th><th>unit</th><th>display unit</th><th>start</th><th>min</th><th>max</th><th>description</th></tr>"
        );
        for v in rows {
            let start = match (v.start_real, v.start_bool) {
                (Some(s), _) if v.var_type == VarType::Integer => format!("{}", s as i64),
                (Some(s), _) => format!("{s:?}"),
                (_, Some(b)) => b.to_string(),
                _ => "(calculated)".to_owned(),
            };
            // (An Integer's bounds as integers: "1", not "1.0".)
            let bound = |m: f64| {
                if v.var_type == VarType::Integer {
                    format!("{}", m as i64)
                } else {
                    format!("{m:?}")
                }
            };
            let min = match (v.min, v.positive) {
                (Some(m), true) => format!("&gt; {}", bound(m)),
                (Some(m), false) => bound(m),
                _ => String::new(),
            };
            let _ = writeln!(
                h,
                "<tr><td><code>{}</code></td><td>{}</td><td>{:?}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                escape(&v.name),
                v.vr,
                v.var_type,
                escape(v.unit.as_deref().unwrap_or("")),
                escape(v.display_unit.as_deref().unwrap_or("")),
                start,
                min,
                v.max.map(bound).unwrap_or_default(),
                escape(&v.description)
            );
        }
        let _ = writeln!(h, "</table>");
    }
    h
}

/// A Markdown page (CommonMark with tables) as an HTML fragment.
pub fn markdown(text: &str) -> String {
    use pulldown_cmark::{html, Options, Parser};
    let mut out = String::new();
    html::push_html(&mut out, Parser::new_ext(text, Options::ENABLE_TABLES));
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn markdown_renders_headings_tables_and_code() {
        let h = super::markdown("# T\n\n| a | b |\n| --- | --- |\n| 1 | `x < y` |\n");
        assert!(h.contains("<h1>T</h1>"));
        assert!(h.contains("<table>") && h.contains("<code>x &lt; y</code>"));
    }

    #[test]
    fn an_escaped_pipe_stays_inside_its_table_cell() {
        // docs/model.md writes |d| in its events table as `\|d\|`.
        let h = super::markdown("| a | b |\n| --- | --- |\n| 1 | `\\|d\\| - R` rises |\n");
        assert!(h.contains("<code>|d| - R</code> rises"), "{h}");
    }
}
