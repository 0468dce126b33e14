//! docs/configuration.md held to the launch file's types: every documented key exists, its
//! range is the one declared on its field (ranges.rs), its default the serde default, and
//! every declared range is documented (`hexmesh_robot::declared::doc`).

use hexmesh_robot::declared::doc;

const DOC: &str = include_str!("../../docs/configuration.md");

#[test]
fn docs_configuration_matches_the_declared_ranges_and_defaults() {
    let rows = doc::rows(DOC, "## The launch file");
    assert!(rows.len() > 130, "{} rows found", rows.len());
    let wrong = doc::problems(&rows, crate::ranges::schema());
    assert!(
        wrong.is_empty(),
        "docs/configuration.md against the launch file's types:\n{}",
        wrong.join("\n")
    );
}
