//! docs/configuration.md held to the launch file's types: every documented key exists, its
//! range is the one declared on its field (ranges.rs), its default the serde default, and
//! every declared range is documented.

use crate::ranges::{self, Bounds, Leaf};
use serde_json::Value;

const DOC: &str = include_str!("../../docs/configuration.md");

/// One row of a table of the launch file's part of the page.
#[derive(Debug)]
struct Row {
    /// `table.key` (arrays of tables without an index: `process.nice`).
    key: String,
    line: usize,
    unit: Option<String>,
    range: Option<String>,
    default: Option<String>,
}

/// A cell's cells, split on the `|` that are not escaped (`\|x\|`).
fn cells(line: &str) -> Vec<String> {
    let mut out = vec![String::new()];
    let mut prev = ' ';
    for ch in line.trim().trim_matches('|').chars() {
        if ch == '|' && prev != '\\' {
            out.push(String::new());
        } else {
            out.last_mut().unwrap().push(ch);
        }
        prev = ch;
    }
    out.iter().map(|c| c.trim().replace("\\|", "|")).collect()
}

/// The names in backticks of a cell.
fn ticked(cell: &str) -> Vec<String> {
    cell.split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect()
}

/// The launch file's rows, each under the table its heading or paragraph names.
fn rows() -> Vec<Row> {
    let mut out = Vec::new();
    let (mut table, mut columns) = (String::new(), Vec::<String>::new());
    for (i, line) in DOC.lines().enumerate() {
        if line.starts_with("## The robot file") {
            break;
        }
        if line.starts_with("### `[") || line.starts_with("`[") {
            let name = line.split('`').nth(1).unwrap_or("");
            table = name.trim_matches(['[', ']']).to_string();
            columns.clear();
        } else if line.starts_with("| key") {
            columns = cells(line);
        } else if line.starts_with("| `") && !columns.is_empty() {
            let c = cells(line);
            let col = |name: &str| {
                let i = columns.iter().position(|x| x == name)?;
                c.get(i).cloned()
            };
            for k in ticked(&c[0]) {
                out.push(Row {
                    key: format!("{table}.{k}"),
                    line: i + 1,
                    unit: col("unit"),
                    range: col("range"),
                    default: col("default"),
                });
            }
        }
    }
    out
}

/// A range's low and high ends, each with whether it is excluded.
type Ends = (Option<(f64, bool)>, Option<(f64, bool)>);

/// A documented range: `[a, b]`, `(a, b)`, `>= a`, `> a`, `|x| <= a`, `within +-a`; an end
/// that names another key (`[0, step_time_s)`) is that key's rule, not a number. The first
/// form with a number counts.
fn documented(cell: &str) -> Option<Ends> {
    let num = |s: &str| s.trim().parse::<f64>().ok();
    let words: Vec<&str> = cell.split_whitespace().collect();
    for (i, w) in cell.char_indices() {
        let rest = &cell[i..];
        if w == '[' || w == '(' {
            let Some(close) = rest.find([']', ')']) else {
                continue;
            };
            let inner = &rest[1..close];
            if let Some((a, b)) = inner.split_once(',') {
                let lo = num(a).map(|v| (v, w == '('));
                let hi = num(b).map(|v| (v, rest.as_bytes()[close] == b')'));
                if lo.is_some() || hi.is_some() {
                    return Some((lo, hi));
                }
            }
        }
    }
    for pair in words.windows(2) {
        let v = num(pair[1].trim_end_matches([',', ';']));
        match (pair[0], v) {
            (">=", Some(v)) => return Some((Some((v, false)), None)),
            (">", Some(v)) => return Some((Some((v, true)), None)),
            ("<=", Some(v)) if cell.contains('|') => {
                return Some((Some((-v, false)), Some((v, false))))
            }
            ("within", _) => {
                if let Some(v) = pair[1].strip_prefix("+-").and_then(num) {
                    return Some((Some((-v, false)), Some((v, false))));
                }
            }
            _ => {}
        }
    }
    None
}

/// The schema of `table.key` with whether the file must set it.
fn property(key: &str) -> Option<(Value, bool)> {
    let root = ranges::schema();
    let (mut s, mut required) = (ranges::resolve(root, root), false);
    for part in key.split('.') {
        if let Some(items) = s.get("items") {
            s = ranges::resolve(items, root);
        }
        let props = s.get("properties")?;
        required = s["required"]
            .as_array()
            .is_some_and(|r| r.iter().any(|x| x == part));
        s = props.get(part)?;
        if part != key.rsplit('.').next().unwrap_or("") {
            s = ranges::resolve(s, root);
        }
    }
    Some((s.clone(), required))
}

/// A documented default against the schema's: "required", "unset"/"none", or a TOML value
/// (a bare word is a string); a note in parentheses after it is not part of it.
fn default_differs(cell: &str, schema: &Value, required: bool) -> Option<String> {
    let cell = cell.split(" (").next().unwrap_or(cell).trim();
    let has = schema.get("default");
    match cell {
        "required" => (!required).then(|| "documented as required, it is not".into()),
        "unset" | "none" => (required || has.is_some_and(|d| !d.is_null())).then(|| match has {
            Some(d) => format!("the default is {d}"),
            None => "the file must set it".into(),
        }),
        _ => {
            let text = cell.replace('`', "");
            let doc: Value = match toml::from_str::<toml::Table>(&format!("v = {text}")) {
                Ok(t) => serde_json::to_value(&t["v"]).unwrap_or_default(),
                Err(_) => Value::String(text.clone()),
            };
            let same = |a: &Value, b: &Value| match (a.as_f64(), b.as_f64()) {
                (Some(x), Some(y)) => x == y,
                _ => a == b,
            };
            let equal = match (&doc, has) {
                (Value::Array(a), Some(Value::Array(b))) => {
                    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| same(x, y))
                }
                (d, Some(h)) => same(d, h),
                (_, None) => false,
            };
            (!equal).then(|| match has {
                Some(d) => format!("the default is {d}"),
                None if required => "the file must set it".into(),
                None => "it has no default".into(),
            })
        }
    }
}

fn bounds_text(b: &Option<(f64, bool)>) -> String {
    b.map_or("none".into(), |(v, open)| {
        format!("{v}{}", if open { " excluded" } else { "" })
    })
}

#[test]
fn docs_configuration_matches_the_declared_ranges_and_defaults() {
    let rows = rows();
    assert!(rows.len() > 130, "{} rows found", rows.len());
    let root = ranges::schema();
    let mut leaves: Vec<Leaf> = Vec::new();
    ranges::declared_leaves(root, root, "", &mut leaves);
    let mut wrong = Vec::new();
    for r in &rows {
        let Some((schema, required)) = property(&r.key) else {
            wrong.push(format!(
                "line {}: `{}` is not a key of the launch file",
                r.line, r.key
            ));
            continue;
        };
        let leaf = leaves.iter().find(|l| l.key == r.key);
        let doc = r.range.as_deref().and_then(documented);
        let declared = leaf.map(|l| (l.bounds.lo, l.bounds.hi));
        // a documented end that names another key is that key's rule (validate)
        if doc != declared {
            let (dl, dh) = doc.unwrap_or((None, None));
            let (sl, sh) = declared.unwrap_or((None, None));
            wrong.push(format!(
                "line {}: `{}` documented [{} .. {}], declared [{} .. {}]",
                r.line,
                r.key,
                bounds_text(&dl),
                bounds_text(&dh),
                bounds_text(&sl),
                bounds_text(&sh)
            ));
        }
        if let Some(unit) = leaf.map(|l| &l.bounds.unit).filter(|u| !u.is_empty()) {
            // the unit column, or the end of the range's interval ("[0, 60] s, >= backoff")
            let range = r.range.as_deref().unwrap_or("");
            let interval = range
                .split_once("] ")
                .or(range.split_once(") "))
                .map_or("", |x| x.1);
            let cell = r.unit.as_deref().unwrap_or(interval);
            if !cell.starts_with(unit.as_str()) {
                wrong.push(format!(
                    "line {}: `{}` documented in `{cell}`, declared in `{unit}`",
                    r.line, r.key
                ));
            }
        }
        if let Some(d) = &r.default {
            if let Some(why) = default_differs(d, &schema, required) {
                wrong.push(format!("line {}: `{}` default `{d}`: {why}", r.line, r.key));
            }
        }
    }
    for l in &leaves {
        if !rows.iter().any(|r| r.key == l.key) {
            wrong.push(format!(
                "`{}` ({}) has no row",
                l.key,
                Bounds::refusal(&l.bounds)
            ));
        }
    }
    assert!(
        wrong.is_empty(),
        "docs/configuration.md against the launch file's types:\n{}",
        wrong.join("\n")
    );
}
