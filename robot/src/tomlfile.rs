//! Loading TOML files into typed configuration with errors that name file, line and key.

use serde::de::DeserializeOwned;
use std::path::Path;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}:{line}: key `{key}`: {message}")]
    Invalid {
        file: String,
        line: usize,
        key: String,
        message: String,
    },
}

impl ConfigError {
    /// An error at a byte offset of a file's text.
    pub fn at(
        file: &str,
        text: &str,
        offset: usize,
        key: &str,
        message: impl Into<String>,
    ) -> Self {
        let line = text[..offset.min(text.len())].matches('\n').count() + 1;
        ConfigError::Invalid {
            file: file.to_string(),
            line,
            key: key.to_string(),
            message: message.into(),
        }
    }

    /// An error about a key given by its table path (`sensor_io.bind`), located by the TOML
    /// parser's spans: the key in that table, wherever and however the file writes it
    /// (`[sensor_io]` then `bind =`, a dotted `sensor_io.bind =`, an inline table). A key the
    /// file leaves to its default is reported at its table.
    pub fn key(file: &str, text: &str, key: &str, message: impl Into<String>) -> Self {
        Self::at(file, text, key_offset(text, key).unwrap_or(0), key, message)
    }

    /// An error about `key` (`can.bus.host`) inside the `index`-th table of the array of
    /// tables `array` (`can.bus`).
    pub fn key_in(
        file: &str,
        text: &str,
        array: &str,
        index: usize,
        key: &str,
        message: impl Into<String>,
    ) -> Self {
        let leaf = key.rsplit('.').next().unwrap_or(key);
        let path = format!("{array}[{index}].{leaf}");
        Self::at(
            file,
            text,
            key_offset(text, &path).unwrap_or(0),
            key,
            message,
        )
    }
}

/// The byte offset of the deepest part of `path` (`a.b`, `a[2].b`) the file writes: the key
/// itself, or the table or array element it would be in.
fn key_offset(text: &str, path: &str) -> Option<usize> {
    use toml::de::{DeTable, DeValue};
    let doc = DeTable::parse(text).ok()?;
    let mut table = doc.get_ref();
    let mut found = None;
    let segs: Vec<&str> = path.split('.').collect();
    for (n, seg) in segs.iter().enumerate() {
        let (name, index) = match seg.split_once('[') {
            Some((n, i)) => (n, i.trim_end_matches(']').parse::<usize>().ok()),
            None => (*seg, None),
        };
        let Some((k, mut v)) = table.iter().find(|(k, _)| k.get_ref().as_ref() == name) else {
            break;
        };
        found = Some(k.span().start);
        if let DeValue::Array(a) = v.get_ref() {
            // an element by index, or (an array of tables without one) the first element
            // that has the next key
            let next = segs.get(n + 1).map(|s| s.split('[').next().unwrap_or(s));
            let has = |e: &&toml::Spanned<DeValue>| match (e.get_ref(), next) {
                (DeValue::Table(t), Some(k)) => t.iter().any(|(x, _)| x.get_ref().as_ref() == k),
                _ => false,
            };
            let e = match index {
                Some(i) => a.get(i),
                None => a.iter().find(has),
            };
            let Some(e) = e else {
                break;
            };
            found = Some(e.span().start);
            v = e;
        }
        let DeValue::Table(t) = v.get_ref() else {
            break;
        };
        table = t;
    }
    found
}

/// The key written on the line that holds `offset` (text before `=`), or the table header.
fn key_on_line(text: &str, offset: usize) -> String {
    let start = text[..offset.min(text.len())]
        .rfind('\n')
        .map_or(0, |i| i + 1);
    let line = text[start..].lines().next().unwrap_or("");
    if let Some((k, _)) = line.split_once('=') {
        k.trim().to_string()
    } else {
        line.trim()
            .trim_matches(|c| c == '[' || c == ']')
            .to_string()
    }
}

fn unknown_field(message: &str) -> Option<String> {
    let rest = message.split("unknown field `").nth(1)?;
    Some(rest.split('`').next()?.to_string())
}

/// The first float of `text` that is NaN or infinite (written `nan`, `inf`, or too large
/// for an f64, like `1e400`): its key path and byte offset. No hexmesh file has a use for one.
fn first_non_finite(text: &str) -> Option<(String, usize)> {
    use toml::de::{DeTable, DeValue};
    fn walk(v: &toml::Spanned<DeValue>, path: &str) -> Option<(String, usize)> {
        match v.get_ref() {
            DeValue::Float(f) => {
                let finite = f.as_str().parse::<f64>().is_ok_and(f64::is_finite);
                (!finite).then(|| (path.to_string(), v.span().start))
            }
            DeValue::Array(a) => a.iter().find_map(|x| walk(x, path)),
            DeValue::Table(t) => table(t, path),
            _ => None,
        }
    }
    fn table(t: &DeTable, path: &str) -> Option<(String, usize)> {
        t.iter().find_map(|(k, v)| {
            let key = k.get_ref().as_ref();
            let p = if path.is_empty() {
                key.to_string()
            } else {
                format!("{path}.{key}")
            };
            walk(v, &p)
        })
    }
    let t = DeTable::parse(text).ok()?;
    table(t.get_ref(), "")
}

pub fn parse<T: DeserializeOwned>(file: &str, text: &str) -> Result<T, ConfigError> {
    if let Some((key, offset)) = first_non_finite(text) {
        return Err(ConfigError::at(
            file,
            text,
            offset,
            &key,
            "not a finite number (NaN and infinities are refused everywhere)",
        ));
    }
    toml::from_str(text).map_err(|e| {
        let message = e.message().trim().to_string();
        let offset = e.span().map_or(0, |s| s.start);
        let key = unknown_field(&message)
            .or_else(|| missing_field(&message))
            .unwrap_or_else(|| key_on_line(text, offset));
        ConfigError::at(file, text, offset, &key, message)
    })
}

fn missing_field(message: &str) -> Option<String> {
    let rest = message.split("missing field `").nth(1)?;
    Some(rest.split('`').next()?.to_string())
}

/// The first array of `text` longer than the one the typed value holds at the same key path
/// (a fixed-size array given extra elements, which the TOML reader drops without a word): its
/// key path, byte offset, and both lengths.
fn first_long_array<T: serde::Serialize>(
    text: &str,
    typed: &T,
) -> Option<(String, usize, usize, usize)> {
    use toml::de::{DeTable, DeValue};
    fn walk(
        v: &toml::Spanned<DeValue>,
        t: Option<&toml::Value>,
        path: &str,
    ) -> Option<(String, usize, usize, usize)> {
        match (v.get_ref(), t) {
            (DeValue::Array(a), Some(toml::Value::Array(b))) => {
                if a.len() > b.len() {
                    return Some((path.to_string(), v.span().start, a.len(), b.len()));
                }
                a.iter().zip(b).find_map(|(x, y)| walk(x, Some(y), path))
            }
            (DeValue::Table(a), Some(toml::Value::Table(b))) => table(a, b, path),
            _ => None,
        }
    }
    fn table(a: &DeTable, b: &toml::Table, path: &str) -> Option<(String, usize, usize, usize)> {
        a.iter().find_map(|(k, v)| {
            let key = k.get_ref().as_ref();
            let p = if path.is_empty() {
                key.to_string()
            } else {
                format!("{path}.{key}")
            };
            walk(v, b.get(key), &p)
        })
    }
    let doc = DeTable::parse(text).ok()?;
    let toml::Value::Table(typed) = toml::Value::try_from(typed).ok()? else {
        return None;
    };
    table(doc.get_ref(), &typed, "")
}

pub fn load<T: DeserializeOwned + serde::Serialize>(
    path: &Path,
) -> Result<(T, String), ConfigError> {
    let text = read(path)?;
    load_text(&path.display().to_string(), text)
}

/// A file's text, which must be UTF-8.
pub fn read(path: &Path) -> Result<String, ConfigError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| ConfigError::Io {
        file: file.clone(),
        source,
    })?;
    String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        ConfigError::Io {
            file: file.clone(),
            source: std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("not UTF-8 text: invalid byte at offset {at}"),
            ),
        }
    })
}

/// [`load`] of a text already read (`file` names it in errors).
pub fn load_text<T: DeserializeOwned + serde::Serialize>(
    file: &str,
    text: String,
) -> Result<(T, String), ConfigError> {
    let file = file.to_string();
    let t: T = parse(&file, &text)?;
    if let Some((key, offset, n, want)) = first_long_array(&text, &t) {
        return Err(ConfigError::at(
            &file,
            &text,
            offset,
            &key,
            format!("{n} elements, {want} expected"),
        ));
    }
    Ok((t, text))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct T {
        a: f64,
        b: Inner,
    }
    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        c: u32,
    }

    fn err(text: &str) -> (usize, String) {
        match parse::<T>("f.toml", text).unwrap_err() {
            ConfigError::Invalid { line, key, .. } => (line, key),
            e => panic!("{e}"),
        }
    }

    fn line_of(text: &str, key: &str) -> usize {
        match ConfigError::key("f.toml", text, key, "m") {
            ConfigError::Invalid { line, .. } => line,
            e => panic!("{e}"),
        }
    }

    /// A key that several tables have is found in its own table, however the file writes it.
    #[test]
    fn a_key_is_located_in_its_own_table() {
        let text = "[plant]\nbind = 1\n\n[sensor_io]\nrobot = 2\nbind = 3\n";
        assert_eq!(line_of(text, "plant.bind"), 2);
        assert_eq!(line_of(text, "sensor_io.bind"), 6);
        let dotted = "[plant]\nbind = 1\n[x]\ny = 0\n";
        let dotted = format!("sensor_io.robot = 2\nsensor_io.bind = 3\n{dotted}");
        assert_eq!(line_of(&dotted, "sensor_io.bind"), 2);
        assert_eq!(line_of(&dotted, "plant.bind"), 4);
        let inline = "plant = { bind = 1 }\nsensor_io = {\n robot = 2, bind = 3 }\n";
        assert_eq!(line_of(inline, "sensor_io.bind"), 3);
        // a key left to its default: its table
        assert_eq!(line_of(text, "sensor_io.deadline_us"), 4);
        let tables = "[[p]]\nname = 1\n[[p]]\nname = 2\nnice = 3\n";
        let at = |i, k| match ConfigError::key_in("f.toml", tables, "p", i, k, "m") {
            ConfigError::Invalid { line, .. } => line,
            e => panic!("{e}"),
        };
        assert_eq!(
            (at(0, "p.name"), at(1, "p.name"), at(1, "p.nice")),
            (2, 4, 5)
        );
        // without an index: the first table of the array that has the key
        assert_eq!(line_of(tables, "p.nice"), 5);
    }

    #[test]
    fn wrong_type_names_line_and_key() {
        assert_eq!(err("a = 1.0\n[b]\nc = \"x\"\n"), (3, "c".into()));
    }

    #[test]
    fn unknown_key_names_line_and_key() {
        assert_eq!(err("a = 1.0\n[b]\nc = 1\nbogus = 2\n"), (4, "bogus".into()));
    }

    #[test]
    fn nan_and_infinities_are_refused_with_line_and_key() {
        assert_eq!(err("a = nan\n[b]\nc = 1\n"), (1, "a".into()));
        assert_eq!(
            err("a = 1.0\n[b]\nc = 1\nd = [1.0, -inf]\n"),
            (4, "b.d".into())
        );
        assert_eq!(err("a = 1e400\n[b]\nc = 1\n"), (1, "a".into()));
    }

    #[test]
    fn an_array_longer_than_its_field_is_refused() {
        #[derive(Debug, Deserialize, serde::Serialize)]
        struct A {
            v: [f64; 3],
            rows: Vec<[u32; 2]>,
        }
        let dir = std::env::temp_dir().join(format!("hexmesh-tomlfile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("a.toml");
        let check = |text: &str| {
            std::fs::write(&f, text).unwrap();
            load::<A>(&f).map(|_| ()).map_err(|e| e.to_string())
        };
        assert!(check("v = [1.0, 2.0, 3.0]\nrows = [[1, 2]]\n").is_ok());
        let e = check("v = [1.0, 2.0, 3.0, 4.0]\nrows = [[1, 2]]\n").unwrap_err();
        assert!(e.contains(":1: key `v`: 4 elements, 3 expected"), "{e}");
        let e = check("v = [1.0, 2.0, 3.0]\nrows = [[1, 2], [3, 4, 5]]\n").unwrap_err();
        assert!(e.contains("key `rows`: 3 elements, 2 expected"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn missing_key_is_named() {
        assert_eq!(err("a = 1.0\n[b]\n").1, "c");
    }
}
