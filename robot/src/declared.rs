//! A setting's range is declared once, on its field: `#[schemars(range(min = .., max = ..))]`,
//! `extend("exclusiveMinimum" = ..)` for an open low end, `extend("x-unit" = "..")` for its
//! unit, `extend("items" = {..})` for each number of an array. The file's JSON Schema carries
//! them, [`first_out_of_range`] finds a value outside them, and [`doc`] holds a page's table
//! to them. What joins two keys (`q_min < q_max`) stays in the loader.
//! The launch file, the robot file and the terrain files are checked this way.

use crate::tomlfile::ConfigError;
use serde_json::Value;

/// A file type's JSON Schema, as a value.
pub fn schema_of<T: schemars::JsonSchema>() -> Value {
    serde_json::to_value(schemars::schema_for!(T)).unwrap_or_default()
}

/// A number's bounds from its schema: each end with whether it is excluded.
#[derive(Debug, Clone, PartialEq)]
pub struct Bounds {
    pub lo: Option<(f64, bool)>,
    pub hi: Option<(f64, bool)>,
    pub unit: String,
}

impl Bounds {
    /// The bounds a schema declares, if any.
    pub fn of(s: &Value) -> Option<Bounds> {
        let num = |k: &str| s.get(k).and_then(Value::as_f64);
        let lo = num("exclusiveMinimum")
            .map(|v| (v, true))
            .or(num("minimum").map(|v| (v, false)));
        let hi = num("exclusiveMaximum")
            .map(|v| (v, true))
            .or(num("maximum").map(|v| (v, false)));
        let unit = s.get("x-unit").and_then(Value::as_str).unwrap_or("");
        (lo.is_some() || hi.is_some()).then(|| Bounds {
            lo,
            hi,
            unit: unit.into(),
        })
    }

    /// Declared by the file's types, not only implied by an unsigned integer's `minimum` 0.
    pub fn declared(s: &Value) -> Option<Bounds> {
        let unsigned = s
            .get("format")
            .and_then(Value::as_str)
            .is_some_and(|f| f.starts_with("uint"));
        Self::of(s).filter(|b| !(unsigned && b.hi.is_none() && b.lo == Some((0.0, false))))
    }

    /// Whether `v` lies inside (a NaN never does).
    pub fn admits(&self, v: f64) -> bool {
        let lo = self
            .lo
            .is_none_or(|(l, open)| if open { v > l } else { v >= l });
        let hi = self
            .hi
            .is_none_or(|(h, open)| if open { v < h } else { v <= h });
        lo && hi && !v.is_nan()
    }

    /// "must be in (0, 600] s", "must be >= 0 m".
    pub fn refusal(&self) -> String {
        let range = match (self.lo, self.hi) {
            (Some((l, lo)), Some((h, ho))) => {
                let (a, b) = (if lo { "(" } else { "[" }, if ho { ")" } else { "]" });
                format!("in {a}{l}, {h}{b}")
            }
            (Some((l, open)), None) => format!("{} {l}", if open { ">" } else { ">=" }),
            (None, Some((h, open))) => format!("{} {h}", if open { "<" } else { "<=" }),
            (None, None) => "a number".into(),
        };
        format!("must be {range} {}", self.unit)
            .trim_end()
            .to_string()
    }
}

/// `s` with its `$ref` followed and an `Option`'s `anyOf [T, null]` taken as `T`.
pub fn resolve<'a>(s: &'a Value, root: &'a Value) -> &'a Value {
    if let Some(r) = s.get("$ref").and_then(Value::as_str) {
        let name = r.trim_start_matches("#/$defs/");
        if let Some(d) = root.get("$defs").and_then(|d| d.get(name)) {
            return resolve(d, root);
        }
    }
    if let Some(any) = s.get("anyOf").and_then(Value::as_array) {
        let not_null: Vec<_> = any.iter().filter(|a| a["type"] != "null").collect();
        if let [one] = not_null[..] {
            return resolve(one, root);
        }
    }
    s
}

/// A number outside its declared range.
#[derive(Debug, Clone, PartialEq)]
pub struct OutOfRange {
    /// Its dotted key (`hydraulics.leakage`; in an array of tables `cylinder.bore`).
    pub key: String,
    /// The `[[array]]` entry it is in: the array's key and the entry's index.
    pub entry: Option<(String, usize)>,
    /// "must be in (0, 0.5] m".
    pub message: String,
}

/// The first number of `v` outside the range `schema` declares for it.
pub fn first_out_of_range(v: &toml::Value, schema: &Value) -> Option<OutOfRange> {
    walk(v, schema, schema, "", None)
}

/// Every number of `value` (a file `file` read from `text`) inside the range `schema`
/// declares for it, else an error at the first one outside, located in the text.
pub fn check<T: serde::Serialize>(
    file: &str,
    text: &str,
    value: &T,
    schema: &Value,
) -> Result<(), ConfigError> {
    let v = toml::Value::try_from(value)
        .map_err(|e| ConfigError::key(file, text, "", e.to_string()))?;
    match first_out_of_range(&v, schema) {
        None => Ok(()),
        Some(OutOfRange {
            key,
            entry: Some((array, i)),
            message,
        }) => Err(ConfigError::key_in(file, text, &array, i, &key, &message)),
        Some(OutOfRange { key, message, .. }) => Err(ConfigError::key(file, text, &key, message)),
    }
}

fn walk(
    v: &toml::Value,
    s: &Value,
    root: &Value,
    key: &str,
    entry: Option<(&str, usize)>,
) -> Option<OutOfRange> {
    let s = resolve(s, root);
    match v {
        toml::Value::Table(t) => t.iter().find_map(|(k, x)| {
            let sub = s
                .get("properties")
                .and_then(|p| p.get(k))
                .or(s.get("additionalProperties"))?;
            walk(x, sub, root, &join(key, k), entry)
        }),
        toml::Value::Array(a) => {
            let items = s.get("items")?;
            a.iter().enumerate().find_map(|(i, x)| {
                let entry = if x.is_table() { Some((key, i)) } else { entry };
                walk(x, items, root, key, entry)
            })
        }
        toml::Value::Integer(_) | toml::Value::Float(_) => {
            let n = v
                .as_float()
                .unwrap_or_else(|| v.as_integer().unwrap_or(0) as f64);
            let b = Bounds::of(s).filter(|b| !b.admits(n))?;
            Some(OutOfRange {
                key: key.into(),
                entry: entry.map(|(a, i)| (a.to_string(), i)),
                message: b.refusal(),
            })
        }
        _ => None,
    }
}

fn join(a: &str, k: &str) -> String {
    if a.is_empty() {
        k.to_string()
    } else {
        format!("{a}.{k}")
    }
}

/// A number (or each number of an array) with a declared range.
#[derive(Debug)]
pub struct Leaf {
    /// As the loader names it (`process.nice`).
    pub key: String,
    /// With an index for each array of tables (`process.0.nice`).
    pub set_key: String,
    pub bounds: Bounds,
    pub integer: bool,
    /// An unsigned integer (a negative value is the parser's to refuse).
    pub unsigned: bool,
    /// An array of this many numbers (0: any length), each within the bounds.
    pub items: Option<usize>,
}

/// Every leaf of `schema` with a declared range.
pub fn declared_leaves(schema: &Value) -> Vec<Leaf> {
    let mut out = Vec::new();
    walk_leaves(schema, schema, "", "", &mut out);
    out
}

fn walk_leaves(s: &Value, root: &Value, key: &str, set_key: &str, out: &mut Vec<Leaf>) {
    let s = resolve(s, root);
    let integer = |s: &Value| {
        s["type"] == "integer"
            || s["type"]
                .as_array()
                .is_some_and(|t| t.contains(&"integer".into()))
    };
    let unsigned = |s: &Value| s["format"].as_str().is_some_and(|f| f.starts_with("uint"));
    if let Some(props) = s.get("properties").and_then(Value::as_object) {
        for (k, sub) in props {
            walk_leaves(sub, root, &join(key, k), &join(set_key, k), out);
        }
    } else if let Some(items) = s.get("items") {
        let items = resolve(items, root);
        if items.get("properties").is_some() {
            walk_leaves(items, root, key, &join(set_key, "0"), out);
        } else if let Some(bounds) = Bounds::declared(items) {
            let n = s.get("minItems").and_then(Value::as_u64).unwrap_or(1);
            out.push(Leaf {
                key: key.into(),
                set_key: set_key.into(),
                bounds,
                integer: integer(items),
                unsigned: unsigned(items),
                items: Some(n as usize),
            });
        }
    } else if let Some(bounds) = Bounds::declared(s) {
        out.push(Leaf {
            key: key.into(),
            set_key: set_key.into(),
            bounds,
            integer: integer(s),
            unsigned: unsigned(s),
            items: None,
        });
    }
}

/// A leaf's value just outside each end it has, as the file would write it (an array of
/// them for an array leaf); an unsigned integer gets no negative one.
pub fn just_outside(leaf: &Leaf) -> Vec<String> {
    let b = &leaf.bounds;
    let below = b.lo.map(|(l, open)| if open { l } else { l - 1.0 });
    let above = b.hi.map(|(h, open)| if open { h } else { h + 1.0 });
    let below = below.filter(|v| !(leaf.unsigned && *v < 0.0));
    below
        .into_iter()
        .chain(above)
        .map(|bad| {
            let one = if leaf.integer {
                format!("{}", bad as i64)
            } else {
                format!("{bad:?}")
            };
            match leaf.items {
                Some(n) => format!("[{}]", vec![one; n.max(1)].join(", ")),
                None => one,
            }
        })
        .collect()
}

/// `text` (a TOML file) with the value at `set_key` (`cylinder.0.bore`) set to `value`
/// (TOML), added to its table when the file leaves it to its default; `None` when the file
/// has no such table or array entry.
pub fn with_value(text: &str, set_key: &str, value: &str) -> Option<String> {
    let mut doc: toml::Value = toml::from_str::<toml::Table>(text).ok()?.into();
    let new: toml::Table = toml::from_str(&format!("v = {value}")).ok()?;
    let (parent, last) = set_key.rsplit_once('.').unwrap_or(("", set_key));
    let mut at = &mut doc;
    for part in parent.split('.').filter(|p| !p.is_empty()) {
        at = match at {
            toml::Value::Array(a) => a.get_mut(part.parse::<usize>().ok()?)?,
            toml::Value::Table(t) => t.get_mut(part)?,
            _ => return None,
        };
    }
    match at {
        toml::Value::Table(t) => {
            t.insert(last.to_string(), new["v"].clone());
        }
        toml::Value::Array(a) => *a.get_mut(last.parse::<usize>().ok()?)? = new["v"].clone(),
        _ => return None,
    }
    toml::to_string(&doc).ok()
}

/// Each leaf `schema` declares a range for, set just outside it ([`just_outside`]) in the
/// file `base` ([`with_value`]) and given to `load`: the leaves checked, and each value that
/// was taken, or refused without naming its key and range, one line each.
pub fn unenforced(
    schema: &Value,
    base: &str,
    load: impl Fn(&str) -> Result<(), String>,
) -> (usize, Vec<String>) {
    let leaves = declared_leaves(schema);
    let mut wrong = Vec::new();
    for leaf in &leaves {
        for bad in just_outside(leaf) {
            let set = format!("{} = {bad}", leaf.set_key);
            let Some(text) = with_value(base, &leaf.set_key, &bad) else {
                wrong.push(format!("{set}: the file has no such key"));
                continue;
            };
            match load(&text) {
                Ok(()) => wrong.push(format!("{set}: taken")),
                Err(e)
                    if e.contains(&format!("`{}`", leaf.key))
                        && e.contains(&leaf.bounds.refusal()) => {}
                Err(e) => wrong.push(format!("{set}: {e}")),
            }
        }
    }
    (leaves.len(), wrong)
}

pub mod doc {
    //! A page's table of a file's keys held to the file's types: every documented key
    //! exists, its range and unit are the declared ones, its default the serde default, and
    //! every declared range is documented.

    use super::{resolve, Bounds, Leaf};
    use serde_json::Value;

    /// One row of a table.
    #[derive(Debug)]
    pub struct Row {
        /// `table.key` (arrays of tables without an index: `process.nice`).
        pub key: String,
        pub line: usize,
        pub unit: Option<String>,
        pub range: Option<String>,
        pub default: Option<String>,
    }

    /// A row's cells, split on the `|` that are not escaped (`\|x\|`).
    fn cells(line: &str) -> Vec<String> {
        let mut out = vec![String::new()];
        let mut prev = ' ';
        for ch in line.trim().trim_matches('|').chars() {
            if ch == '|' && prev != '\\' {
                out.push(String::new());
            } else if let Some(last) = out.last_mut() {
                last.push(ch);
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

    /// The rows of the tables between the heading that starts with `from` and the next
    /// heading of its level or above. A row's key is its table's (named by a `` `[table]` ``
    /// heading or paragraph) dotted with the row's first cell; with no table named, the cell.
    pub fn rows(page: &str, from: &str) -> Vec<Row> {
        let level = from.chars().take_while(|&c| c == '#').count();
        let mut out = Vec::new();
        let (mut on, mut table, mut columns) = (false, String::new(), Vec::<String>::new());
        for (i, line) in page.lines().enumerate() {
            let heading = line.chars().take_while(|&c| c == '#').count();
            if line.starts_with(from) {
                on = true;
                continue;
            }
            if on && heading > 0 && heading <= level {
                break;
            }
            if !on {
                continue;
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
                        key: super::join(&table, &k),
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

    /// A documented range: `[a, b]`, `(a, b)`, `>= a`, `> a`, `|x| <= a`, `within +-a`; an
    /// end that names another key (`[0, step_time_s)`) is that key's rule, not a number. The
    /// first form with a number counts.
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
                    let v = pair[1].trim_end_matches([',', ';']).strip_prefix("+-");
                    if let Some(v) = v.and_then(num) {
                        return Some((Some((-v, false)), Some((v, false))));
                    }
                }
                _ => {}
            }
        }
        None
    }

    /// The schema of `table.key` with whether the file must set it.
    fn property(root: &Value, key: &str) -> Option<(Value, bool)> {
        let (mut s, mut required) = (resolve(root, root), false);
        for part in key.split('.') {
            if let Some(items) = s.get("items") {
                s = resolve(items, root);
            }
            let props = s.get("properties")?;
            required = s["required"]
                .as_array()
                .is_some_and(|r| r.iter().any(|x| x == part));
            s = props.get(part)?;
            if part != key.rsplit('.').next().unwrap_or("") {
                s = resolve(s, root);
            }
        }
        Some((s.clone(), required))
    }

    /// A documented default against the schema's: "required", "unset"/"none", or a TOML
    /// value (a bare word is a string); a note in parentheses after it is not part of it.
    fn default_differs(cell: &str, schema: &Value, required: bool) -> Option<String> {
        let cell = cell.split(" (").next().unwrap_or(cell).trim();
        let has = schema.get("default");
        match cell {
            "required" => (!required).then(|| "documented as required, it is not".into()),
            "unset" | "none" => {
                (required || has.is_some_and(|d| !d.is_null())).then(|| match has {
                    Some(d) => format!("the default is {d}"),
                    None => "the file must set it".into(),
                })
            }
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

    /// What `rows` say that `schema` does not, one line each; empty when they agree and
    /// every declared range has a row.
    pub fn problems(rows: &[Row], schema: &Value) -> Vec<String> {
        let leaves: Vec<Leaf> = super::declared_leaves(schema);
        let mut wrong = Vec::new();
        for r in rows {
            let Some((s, required)) = property(schema, &r.key) else {
                wrong.push(format!(
                    "line {}: `{}` is not a key of the file",
                    r.line, r.key
                ));
                continue;
            };
            let leaf = leaves.iter().find(|l| l.key == r.key);
            let doc = r.range.as_deref().and_then(documented);
            let declared = leaf.map(|l| (l.bounds.lo, l.bounds.hi));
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
                if let Some(why) = default_differs(d, &s, required) {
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
        wrong
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn bounds_read_from_a_schema_admit_and_refuse_as_declared() {
        let b =
            Bounds::of(&json!({"exclusiveMinimum": 0.0, "maximum": 600, "x-unit": "s"})).unwrap();
        assert!(b.admits(600.0) && b.admits(1e-9));
        assert!(!b.admits(0.0) && !b.admits(600.5) && !b.admits(f64::NAN));
        assert_eq!(b.refusal(), "must be in (0, 600] s");
        let b = Bounds::of(&json!({"minimum": 0.0})).unwrap();
        assert!(b.admits(1e300) && !b.admits(-1.0));
        assert_eq!(b.refusal(), "must be >= 0");
        assert_eq!(Bounds::of(&json!({"type": "number"})), None);
        // an unsigned integer's implied minimum is not a declared range
        let u = json!({"type": "integer", "format": "uint64", "minimum": 0});
        assert!(Bounds::of(&u).is_some() && Bounds::declared(&u).is_none());
    }

    #[derive(serde::Serialize, schemars::JsonSchema)]
    struct F {
        #[schemars(range(max = 2.0), extend("exclusiveMinimum" = 0.0, "x-unit" = "m"))]
        a: f64,
        #[schemars(extend("items" = {"type": "number", "minimum": -1.0, "maximum": 1.0}))]
        v: [f64; 2],
        row: Vec<R>,
    }
    #[derive(serde::Serialize, schemars::JsonSchema)]
    struct R {
        #[schemars(range(min = 1))]
        n: u32,
    }

    /// The first number outside its range is found by key, in an array or an array of
    /// tables too; a file inside every range has none.
    #[test]
    fn a_number_outside_its_declared_range_is_found_by_key() {
        let s = schema_of::<F>();
        let find = |text: &str| first_out_of_range(&toml::from_str(text).unwrap(), &s);
        let ok = "a = 2.0\nv = [-1.0, 1.0]\n[[row]]\nn = 1\n";
        assert_eq!(find(ok), None);
        let e = find(&ok.replace("a = 2.0", "a = 0.0")).unwrap();
        assert_eq!(
            (e.key.as_str(), e.message.as_str()),
            ("a", "must be in (0, 2] m")
        );
        let e = find(&ok.replace("1.0]", "1.5]")).unwrap();
        assert_eq!((e.key.as_str(), e.entry), ("v", None));
        let e = find(&format!("{ok}[[row]]\nn = 0\n")).unwrap();
        assert_eq!(
            (e.key.as_str(), e.entry),
            ("row.n", Some(("row".into(), 1)))
        );
        let leaves = declared_leaves(&s);
        let keys: Vec<_> = leaves.iter().map(|l| l.set_key.as_str()).collect();
        assert_eq!(keys, ["a", "row.0.n", "v"]);
        // each value just outside is found, at the key the leaf names
        for l in &leaves {
            for bad in just_outside(l) {
                let text = with_value(ok, &l.set_key, &bad).unwrap();
                assert_eq!(find(&text).map(|e| e.key), Some(l.key.clone()), "{text}");
            }
        }
        assert_eq!(with_value(ok, "row.3.n", "1"), None);
        assert_eq!(with_value(ok, "nothing.n", "1"), None);
        let added = with_value("[t]\n", "t.n", "2").unwrap();
        assert_eq!(
            toml::from_str::<toml::Table>(&added).unwrap()["t"]["n"].as_integer(),
            Some(2)
        );
    }
}
