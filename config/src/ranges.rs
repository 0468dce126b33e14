//! A setting's range is declared once, on its field: `#[schemars(range(min = .., max = ..))]`,
//! `extend("exclusiveMinimum" = ..)` for an open low end, `extend("x-unit" = "..")` for its
//! unit. The launch file's JSON Schema carries them (editors check them), [`check`] refuses a
//! file outside them (`hexmesh_robot::declared`), and a test holds docs/configuration.md to them. What joins two keys
//! (`contact_off_n < contact_on_n`) stays in the section's `validate`.

use crate::{Check, LaunchFile};
use hexmesh_robot::declared;
use hexmesh_robot::tomlfile::ConfigError;
use serde_json::Value;
use std::sync::OnceLock;

/// The launch file's schema, made once.
pub(crate) fn schema() -> &'static Value {
    static SCHEMA: OnceLock<Value> = OnceLock::new();
    SCHEMA.get_or_init(LaunchFile::json_schema)
}

/// Every number of `file` inside its declared range, else the first one outside, by key.
pub(crate) fn check(file: &LaunchFile, c: &Check) -> Result<(), ConfigError> {
    declared::check(c.file, c.text, file, schema())
}
