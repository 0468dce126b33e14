//! The launch file's JSON Schema (`hexmesh launch --schema`): generated from the configuration
//! types, shipped as docs/launch.schema.json for editors, and checked by an independent
//! validator (Python's `jsonschema`) against every shipped launch file.

mod common;

use common::*;
use std::process::Command;

fn schema() -> String {
    let out = Command::new(hexmesh())
        .args(["launch", "--schema"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn the_shipped_schema_is_the_generated_one() {
    let shipped = std::fs::read_to_string(repo().join("docs/launch.schema.json")).unwrap();
    assert!(
        shipped == schema(),
        "docs/launch.schema.json is stale: hexmesh launch --schema > docs/launch.schema.json"
    );
}

/// Validates TOML files against the schema; prints one line per file: `ok` or the first error.
const VALIDATE: &str = r#"
import json, sys, tomllib, jsonschema
schema = json.load(open(sys.argv[1]))
jsonschema.Draft202012Validator.check_schema(schema)
v = jsonschema.Draft202012Validator(schema)
for path in sys.argv[2:]:
    with open(path, "rb") as f:
        doc = tomllib.load(f)
    errors = sorted(v.iter_errors(doc), key=lambda e: list(e.path))
    print(path, "ok" if not errors else "error: " + errors[0].message)
"#;

#[test]
fn every_shipped_launch_file_passes_the_schema_and_broken_ones_do_not() {
    let dir = std::env::temp_dir().join(format!("hexmesh-schema-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let schema_file = dir.join("launch.schema.json");
    std::fs::write(&schema_file, schema()).unwrap();
    let mut files: Vec<std::path::PathBuf> = std::fs::read_dir(repo())
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy();
            n.starts_with("launch") && n.ends_with(".toml")
        })
        .collect();
    files.sort();
    assert!(files.len() >= 4, "{files:?}");
    let base = std::fs::read_to_string(repo().join("launch.toml")).unwrap();
    let broken = [
        (
            "unknown-key",
            base.replacen("seed = 1", "seed = 1\nsede = 2", 1),
        ),
        (
            "wrong-type",
            base.replacen("substeps = 5", "substeps = \"ten\"", 1),
        ),
        (
            "bad-enum",
            base.replacen("method = \"ic\"", "method = \"pid\"", 1),
        ),
        (
            "out-of-range",
            base.replacen("substeps = 5", "substeps = 5000", 1),
        ),
    ];
    for (name, text) in &broken {
        assert_ne!(text, &base, "{name}: the edit found its text");
        let p = dir.join(format!("{name}.toml"));
        std::fs::write(&p, text).unwrap();
        files.push(p);
    }
    let out = Command::new("python3")
        .arg("-c")
        .arg(VALIDATE)
        .arg(&schema_file)
        .args(&files)
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "validator: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{report}");
    for line in report.lines() {
        let broken = broken
            .iter()
            .any(|(n, _)| line.contains(&format!("{n}.toml")));
        assert_eq!(line.ends_with(" ok"), !broken, "{line}");
    }
    assert_eq!(report.lines().count(), files.len());
}
