//! The event code table (issue 12): in every log as metadata, equal to `EventCode::ALL`, and in
//! `docs/fault-model.md` (every code documented, names matching).

use std::collections::BTreeMap;

use crate::faults_support::*;
use halc::record::{EventCode, LogReader, Severity};

/// Asserts that `log` carries this version's event code and severity tables.
pub fn assert_event_tables(log: &LogReader) {
    let tables = log
        .event_tables()
        .unwrap_or_else(|| panic!("{}: no halc.event_codes metadata", log.path().display()));
    let codes: BTreeMap<u32, String> = EventCode::ALL
        .into_iter()
        .map(|c| (c.code(), c.name().to_owned()))
        .collect();
    let severities: BTreeMap<u8, String> = Severity::ALL
        .into_iter()
        .map(|s| (s.code(), s.name().to_owned()))
        .collect();
    assert_eq!(tables.codes, codes, "{}", log.path().display());
    assert_eq!(tables.severities, severities, "{}", log.path().display());
}

#[test]
fn controller_and_plant_logs_carry_the_event_code_table() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = robust_config(&unique_robot("codes"));
    config.run.duration_s = 0.05;
    let cfg = write(dir.path(), "cfg", &config);
    let mut launch = spawn_launch(dir.path(), &cfg, "ec", &["--fast"]);
    assert_eq!(launch.wait(SOON).code(), Some(0), "{}", launch.output());
    for path in [
        controller_log(dir.path(), "ec"),
        plant_log(dir.path(), "ec"),
    ] {
        assert_event_tables(&complete_log(&path));
    }
}

/// The rows `(code, name)` of the table under `## Event codes` in `markdown`.
fn documented_codes(markdown: &str) -> Vec<(u32, String)> {
    let section = markdown
        .split("\n## ")
        .find(|s| s.starts_with("Event codes"))
        .expect("docs/fault-model.md has a `## Event codes` section");
    section
        .lines()
        .filter_map(|line| {
            let cells: Vec<&str> = line.trim().strip_prefix('|')?.split('|').collect();
            let code = cells.first()?.trim().parse().ok()?;
            let name = cells.get(1)?.trim().trim_matches('`').to_owned();
            Some((code, name))
        })
        .collect()
}

#[test]
fn the_fault_model_documents_every_event_code() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/fault-model.md");
    let doc = std::fs::read_to_string(path).unwrap();
    let documented = documented_codes(&doc);
    let expected: Vec<(u32, String)> = EventCode::ALL
        .into_iter()
        .map(|c| (c.code(), c.name().to_owned()))
        .collect();
    assert_eq!(
        documented, expected,
        "the `## Event codes` table of docs/fault-model.md must list EventCode::ALL, in order"
    );
}
