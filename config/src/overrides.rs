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

/// The keys of a launch file that name files, read relative to the launch file's directory
/// (`Launch`'s `robot_path`, `posture_net_path`, `terrain_path`, `dbc_path`).
pub const PATH_KEYS: [&str; 4] = [
    "mesh.robot",
    "planner.posture.net",
    "plant.terrain",
    "can.dbc",
];

/// A launch text edited as TOML (comments and layout kept), for the commands and tests that
/// derive launch files from the shipped ones. Every edit names a key; one that finds nothing
/// to edit is an error, never a silent no-op.
pub struct LaunchEdit {
    doc: DocumentMut,
}

impl LaunchEdit {
    pub fn parse(text: &str) -> Result<Self, String> {
        Ok(LaunchEdit {
            doc: text.parse().map_err(|e| format!("{e}"))?,
        })
    }

    /// The value at dotted `key` (`planner.body_height`, `process.3.nice`), if the file has it.
    pub fn get(&self, key: &str) -> Option<&Value> {
        let parts: Vec<&str> = key.split('.').collect();
        let (last, tables) = parts.split_last()?;
        let mut t: &dyn toml_edit::TableLike = self.doc.as_table();
        let mut rest = tables;
        while let Some((head, tail)) = rest.split_first() {
            t = match t.get(head)? {
                Item::Table(sub) => sub,
                Item::ArrayOfTables(a) => {
                    let (idx, tail2) = tail.split_first()?;
                    rest = tail2;
                    t = a.get(idx.parse().ok()?)?;
                    continue;
                }
                Item::Value(Value::InlineTable(it)) => it,
                _ => return None,
            };
            rest = tail;
        }
        t.get(last)?.as_value()
    }

    /// `key` set to `value`: replaced (its comment kept) or added with its tables. Whether
    /// the key belongs to the schema is the loader's check (an unknown key is refused there).
    pub fn set(&mut self, key: &str, value: impl Into<Value>) -> Result<&mut Self, String> {
        let parts: Vec<&str> = key.split('.').collect();
        set_in(self.doc.as_table_mut(), &parts, value.into())?;
        Ok(self)
    }

    /// `key` set to the TOML value `literal` (`500`, `"tripod"`, `[0, 1]`), as [`Self::set`];
    /// an error when `literal` is not a TOML value.
    pub fn set_literal(&mut self, key: &str, literal: &str) -> Result<&mut Self, String> {
        let v: Value = literal
            .parse()
            .map_err(|e| format!("`{literal}` is not a TOML value: {e}"))?;
        self.set(key, v)
    }

    /// `key`'s value replaced; an error when the file does not have the key.
    pub fn replace(&mut self, key: &str, value: impl Into<Value>) -> Result<&mut Self, String> {
        if self.get(key).is_none() {
            return Err(format!("the launch file has no `{key}` to replace"));
        }
        self.set(key, value)
    }

    /// The table or key at dotted `key` removed; an error when there is none.
    pub fn remove(&mut self, key: &str) -> Result<&mut Self, String> {
        let parts: Vec<&str> = key.split('.').collect();
        let (last, tables) = parts.split_last().ok_or("an empty key")?;
        let missing = || format!("the launch file has no `{key}` to remove");
        let mut t = self.doc.as_table_mut();
        let mut rest = tables;
        while let Some((head, tail)) = rest.split_first() {
            t = match t.get_mut(head).ok_or_else(missing)? {
                Item::Table(sub) => {
                    rest = tail;
                    sub
                }
                Item::ArrayOfTables(a) => {
                    let (idx, tail) = tail.split_first().ok_or_else(missing)?;
                    rest = tail;
                    let i: usize = idx.parse().map_err(|_| missing())?;
                    a.get_mut(i).ok_or_else(missing)?
                }
                _ => return Err(missing()),
            };
        }
        t.remove(last)
            .map(|_| ())
            .ok_or_else(|| format!("the launch file has no `{key}` to remove"))?;
        Ok(self)
    }

    /// Every file the launch file names (the keys of [`PATH_KEYS`] it has) made absolute
    /// against `dir`, the directory the file was written for: the text then loads the same
    /// from anywhere. A path already absolute stays.
    pub fn absolute_paths(&mut self, dir: &std::path::Path) -> Result<&mut Self, String> {
        for key in PATH_KEYS {
            if let Some(rel) = self.get(key).and_then(Value::as_str).map(str::to_string) {
                self.set(key, dir.join(rel).display().to_string())?;
            }
        }
        Ok(self)
    }

    /// `from` replaced by `to` in every string value of the file (in arrays and inline
    /// tables too; comments, keys and layout untouched): a path prefix moved, say. The count
    /// of values changed; an error when none holds `from`.
    pub fn rewrite_strings(&mut self, from: &str, to: &str) -> Result<usize, String> {
        struct Rewrite<'a> {
            from: &'a str,
            to: &'a str,
            changed: usize,
        }
        impl toml_edit::visit_mut::VisitMut for Rewrite<'_> {
            fn visit_value_mut(&mut self, v: &mut Value) {
                if let Value::String(s) = v {
                    if s.value().contains(self.from) {
                        let decor = s.decor().clone();
                        let mut new =
                            toml_edit::Formatted::new(s.value().replace(self.from, self.to));
                        *new.decor_mut() = decor;
                        *s = new;
                        self.changed += 1;
                    }
                }
                toml_edit::visit_mut::visit_value_mut(self, v);
            }
        }
        let mut r = Rewrite {
            from,
            to,
            changed: 0,
        };
        toml_edit::visit_mut::VisitMut::visit_document_mut(&mut r, &mut self.doc);
        if r.changed == 0 {
            return Err(format!("no string value of the launch file holds `{from}`"));
        }
        Ok(r.changed)
    }
}

impl std::fmt::Display for LaunchEdit {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{}", self.doc)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(s: &str) -> Set {
        s.parse().unwrap()
    }

    #[test]
    fn the_files_a_launch_file_names_are_made_absolute() {
        let text = "[mesh]\nrobot = \"robot.toml\"\n[plant]\nterrain = \"/abs/t.toml\"\n";
        let mut e = LaunchEdit::parse(text).unwrap();
        e.absolute_paths(std::path::Path::new("/repo")).unwrap();
        assert_eq!(
            e.get("mesh.robot").and_then(Value::as_str),
            Some("/repo/robot.toml")
        );
        assert_eq!(
            e.get("plant.terrain").and_then(Value::as_str),
            Some("/abs/t.toml")
        );
        assert!(
            e.get("can.dbc").is_none(),
            "a key the file lacks is not added"
        );
    }

    #[test]
    fn strings_are_rewritten_in_values_only_and_a_rewrite_that_finds_none_fails() {
        let text = "# /tmp/p in a comment\n[can]\ndbc = \"/tmp/p.dbc\"  # kept\n[[can.bus]]\nhost = \"slcan:/tmp/p0\"\n\n[[process]]\nargs = [\"x\", \"link=/tmp/p0\"]\nenv = { A = \"/tmp/p1\" }\n";
        let mut e = LaunchEdit::parse(text).unwrap();
        assert_eq!(e.rewrite_strings("/tmp/p", "/run/q"), Ok(4));
        let out = e.to_string();
        assert!(out.starts_with("# /tmp/p in a comment\n"), "{out}");
        assert!(out.contains("dbc = \"/run/q.dbc\"  # kept"), "{out}");
        assert!(out.contains("args = [\"x\", \"link=/run/q0\"]"), "{out}");
        assert!(out.contains("A = \"/run/q1\""), "{out}");
        assert!(e.rewrite_strings("/tmp/p", "/x").is_err());
    }

    #[test]
    fn a_launch_edit_that_finds_nothing_fails() {
        let text = "[mesh]\nrobot = \"robot.toml\"  # the robot\n[planner]\nbody_height = 0.4\n\n[planner.posture]\nnet = \"n.toml\"\n\n[[process]]\nname = \"a\"\n";
        let mut e = LaunchEdit::parse(text).unwrap();
        assert_eq!(
            e.get("mesh.robot").and_then(Value::as_str),
            Some("robot.toml")
        );
        assert_eq!(e.get("process.0.name").and_then(Value::as_str), Some("a"));
        assert!(e.get("planner.body_heigt").is_none());
        e.replace("planner.body_height", 0.5).unwrap();
        e.set("planner.torso_pitch_deg", 3.0).unwrap();
        e.set_literal("planner.gait", "\"tripod\"").unwrap();
        assert!(
            e.set_literal("planner.gait", "tripod").is_err(),
            "not a TOML value"
        );
        e.replace("mesh.robot", "/abs/robot.toml").unwrap();
        e.remove("planner.posture").unwrap();
        let err = e.replace("planner.body_heigt", 0.5).err().unwrap();
        assert!(err.contains("no `planner.body_heigt`"), "{err}");
        assert!(e.remove("planner.posture").is_err(), "removed twice");
        assert!(e.remove("nothing.here").is_err());
        e.remove("process.0.name").unwrap();
        assert!(e.get("process.0.name").is_none());
        assert!(e.remove("process.1.name").is_err());
        let out = e.to_string();
        assert!(
            out.contains("robot = \"/abs/robot.toml\"  # the robot"),
            "{out}"
        );
        assert!(out.contains("body_height = 0.5") && out.contains("torso_pitch_deg = 3.0"));
        assert!(out.contains("gait = \"tripod\""), "{out}");
        assert!(
            !out.contains("[planner.posture]") && !out.contains("n.toml"),
            "{out}"
        );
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
