//! A setting's range is declared once, on its field: `#[schemars(range(min = .., max = ..))]`,
//! `extend("exclusiveMinimum" = ..)` for an open low end, `extend("x-unit" = "..")` for its
//! unit. The launch file's JSON Schema carries them (editors check them), [`check`] refuses a
//! file outside them, and a test holds docs/configuration.md to them. What joins two keys
//! (`contact_off_n < contact_on_n`) stays in the section's `validate`.

use crate::{Check, LaunchFile};
use hexmesh_robot::tomlfile::ConfigError;
use serde_json::Value;
use std::sync::OnceLock;

/// A number's bounds from its schema: each end with whether it is excluded.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Bounds {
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
    #[cfg(test)]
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

/// The launch file's schema, made once.
pub(crate) fn schema() -> &'static Value {
    static SCHEMA: OnceLock<Value> = OnceLock::new();
    SCHEMA.get_or_init(LaunchFile::json_schema)
}

/// `s` with its `$ref` followed and an `Option`'s `anyOf [T, null]` taken as `T`.
pub(crate) fn resolve<'a>(s: &'a Value, root: &'a Value) -> &'a Value {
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

/// Every number of `file` inside its declared range, else the first one outside, by key.
pub(crate) fn check(file: &LaunchFile, c: &Check) -> Result<(), ConfigError> {
    let v = toml::Value::try_from(file).map_err(|e| c.key("", e.to_string()))?;
    let root = schema();
    walk(&v, root, root, "", None, c)
}

/// Where a value sits: its dotted key, and the `[[array]]` entry it is in.
fn walk(
    v: &toml::Value,
    s: &Value,
    root: &Value,
    key: &str,
    entry: Option<(&str, usize)>,
    c: &Check,
) -> Result<(), ConfigError> {
    let s = resolve(s, root);
    match v {
        toml::Value::Table(t) => {
            for (k, x) in t {
                let sub = s
                    .get("properties")
                    .and_then(|p| p.get(k))
                    .or(s.get("additionalProperties"));
                if let Some(sub) = sub {
                    let key = if key.is_empty() {
                        k.clone()
                    } else {
                        format!("{key}.{k}")
                    };
                    walk(x, sub, root, &key, entry, c)?;
                }
            }
        }
        toml::Value::Array(a) => {
            if let Some(items) = s.get("items") {
                for (i, x) in a.iter().enumerate() {
                    let entry = if x.is_table() { Some((key, i)) } else { entry };
                    walk(x, items, root, key, entry, c)?;
                }
            }
        }
        toml::Value::Integer(_) | toml::Value::Float(_) => {
            let n = v
                .as_float()
                .unwrap_or_else(|| v.as_integer().unwrap_or(0) as f64);
            if let Some(b) = Bounds::of(s).filter(|b| !b.admits(n)) {
                let msg = b.refusal();
                return Err(match entry {
                    Some((array, i)) => c.key_in(array, i, key, &msg),
                    None => c.key(key, msg),
                });
            }
        }
        _ => {}
    }
    Ok(())
}

/// A number (or each number of an array) with a declared range, for the tests that hold
/// the loader and docs/configuration.md to the declarations.
#[cfg(test)]
#[derive(Debug)]
pub(crate) struct Leaf {
    /// As the loader names it (`process.nice`).
    pub key: String,
    /// As `--set` names it (`process.0.nice`).
    pub set_key: String,
    pub bounds: Bounds,
    pub integer: bool,
    /// An unsigned integer (a negative value is the parser's to refuse).
    pub unsigned: bool,
    /// An array of this many numbers (0: any length), each within the bounds.
    pub items: Option<usize>,
}

/// Every leaf of `s` with a declared range.
#[cfg(test)]
pub(crate) fn declared_leaves(s: &Value, root: &Value, key: &str, out: &mut Vec<Leaf>) {
    walk_leaves(s, root, key, key, out)
}

#[cfg(test)]
fn walk_leaves(s: &Value, root: &Value, key: &str, set_key: &str, out: &mut Vec<Leaf>) {
    let s = resolve(s, root);
    let join = |a: &str, k: &str| {
        if a.is_empty() {
            k.to_string()
        } else {
            format!("{a}.{k}")
        }
    };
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
}
