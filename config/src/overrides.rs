//! `--set KEY=VALUE`: command-line overrides of launch-file keys, applied to the file's TOML
//! (`toml_edit`, comments and layout kept) before it is parsed, so that an override is checked
//! exactly as the file's own value is. The launcher passes them to every process in
//! `HEXMESH_SET` (one `KEY=VALUE` per line), so each process loads the same edited file.

use toml_edit::{DocumentMut, Item, Table, Value};

/// Environment variable carrying the overrides to the mesh's processes.
pub const ENV: &str = "HEXMESH_SET";

/// One `KEY=VALUE`: a dotted key (`planner.step_time_s`, `process.3.nice`: an index into a
/// list of tables) and a TOML value (`2.5`, `true`, `[0, 1]`; anything else is a string).
#[derive(Debug, Clone, PartialEq)]
pub struct Set {
    pub key: String,
    pub value: String,
}

impl std::fmt::Display for Set {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{}={}", self.key, self.value)
    }
}

impl std::str::FromStr for Set {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let (key, value) = s
            .split_once('=')
            .ok_or_else(|| format!("`{s}`: expected KEY=VALUE, e.g. planner.step_time_s=2.5"))?;
        let key = key.trim();
        let ok = !key.is_empty()
            && key
                .split('.')
                .all(|p| !p.is_empty() && p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'));
        if !ok {
            return Err(format!(
                "`{key}`: a key is dotted names of letters, digits and _ (planner.step_time_s)"
            ));
        }
        Ok(Set {
            key: key.to_string(),
            value: value.trim().to_string(),
        })
    }
}

/// The overrides in `HEXMESH_SET`, or none.
pub fn from_env() -> Result<Vec<Set>, String> {
    match std::env::var(ENV) {
        Ok(v) => v
            .lines()
            .filter(|l| !l.trim().is_empty())
            .map(str::parse)
            .collect(),
        Err(_) => Ok(Vec::new()),
    }
}

/// `sets` as the value of [`ENV`].
pub fn to_env(sets: &[Set]) -> String {
    sets.iter().map(|s| format!("{s}\n")).collect()
}

/// `text` with `set` applied: the key's value replaced, or the key added (with its tables).
/// Whether the key exists in the file's schema and the value is in range is the loader's check.
pub fn apply(text: &str, set: &Set) -> Result<String, String> {
    let mut doc: DocumentMut = text.parse().map_err(|e| format!("{e}"))?;
    let value = set
        .value
        .parse::<Value>()
        .unwrap_or_else(|_| Value::from(set.value.as_str()));
    let parts: Vec<&str> = set.key.split('.').collect();
    set_in(doc.as_table_mut(), &parts, value)?;
    Ok(doc.to_string())
}

fn set_in(t: &mut Table, parts: &[&str], v: Value) -> Result<(), String> {
    let (head, rest) = parts.split_first().ok_or("an empty key")?;
    if rest.is_empty() {
        let decor = t
            .get(head)
            .and_then(Item::as_value)
            .map(|old| old.decor().clone());
        let mut v = v;
        if let Some(d) = decor {
            // keep the line's comment
            *v.decor_mut() = d;
        }
        t.insert(head, Item::Value(v));
        return Ok(());
    }
    if !t.contains_key(head) {
        let mut n = Table::new();
        n.set_implicit(true);
        t.insert(head, Item::Table(n));
    }
    match t.get_mut(head) {
        Some(Item::Table(sub)) => set_in(sub, rest, v),
        Some(Item::ArrayOfTables(a)) => {
            let (idx, rest) = rest.split_first().ok_or("a key after the index")?;
            let i: usize = idx.parse().map_err(|_| {
                format!("`{head}` is a list of tables: give an index, {head}.0.KEY")
            })?;
            let len = a.len();
            let sub = a
                .get_mut(i)
                .ok_or_else(|| format!("`{head}` has {len} entries, no index {i}"))?;
            if rest.is_empty() {
                return Err(format!("`{head}.{i}` is a table: name one of its keys"));
            }
            set_in(sub, rest, v)
        }
        Some(Item::Value(Value::InlineTable(it))) if rest.len() == 1 => {
            it.insert(rest[0], v);
            Ok(())
        }
        _ => Err(format!("`{head}` is a value, not a table")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(s: &str) -> Set {
        s.parse().unwrap()
    }

    #[test]
    fn a_value_is_replaced_in_place_with_its_comment() {
        let text = "[planner]\nstep_time_s = 3.0   # s\nlift_height = 0.3\n";
        let out = apply(text, &set("planner.step_time_s=2.5")).unwrap();
        assert_eq!(
            out,
            "[planner]\nstep_time_s = 2.5   # s\nlift_height = 0.3\n"
        );
    }

    #[test]
    fn strings_numbers_arrays_and_new_tables() {
        let text = "[mesh]\nclock = \"realtime\"\ncpus = [0]\n";
        let out = apply(text, &set("mesh.clock=lockstep")).unwrap();
        assert!(out.contains("clock = \"lockstep\""), "{out}");
        let out = apply(&out, &set("mesh.cpus=[0, 1]")).unwrap();
        assert!(out.contains("cpus = [0, 1]"), "{out}");
        let out = apply(&out, &set("planner.friction.mu_min=0.5")).unwrap();
        let v: toml::Table = toml::from_str(&out).unwrap();
        assert_eq!(v["planner"]["friction"]["mu_min"].as_float(), Some(0.5));
    }

    #[test]
    fn an_entry_of_a_list_of_tables_by_index() {
        let text = "[[process]]\nname = \"a\"\n\n[[process]]\nname = \"b\"\nnice = 0\n";
        let out = apply(text, &set("process.1.nice=5")).unwrap();
        let v: toml::Table = toml::from_str(&out).unwrap();
        assert_eq!(v["process"][1]["nice"].as_integer(), Some(5));
        assert_eq!(v["process"][0].get("nice"), None);
        assert!(apply(text, &set("process.2.nice=5"))
            .unwrap_err()
            .contains("2 entries"));
        assert!(apply(text, &set("process.nice=5"))
            .unwrap_err()
            .contains("index"));
    }

    #[test]
    fn malformed_overrides_are_refused() {
        assert!("planner.step_time_s".parse::<Set>().is_err());
        assert!("=3".parse::<Set>().is_err());
        assert!("planner..x=3".parse::<Set>().is_err());
        assert!("plan ner.x=3".parse::<Set>().is_err());
        let text = "[mesh]\nseed = 1\n";
        assert!(apply(text, &set("mesh.seed.x=1"))
            .unwrap_err()
            .contains("not a table"));
    }

    #[test]
    fn the_environment_form_round_trips() {
        let sets = vec![set("a.b=1"), set("c.d=x=y")];
        let env = to_env(&sets);
        let back: Vec<Set> = env.lines().map(|l| l.parse().unwrap()).collect();
        assert_eq!(back, sets);
        assert_eq!(back[1].value, "x=y");
    }
}
