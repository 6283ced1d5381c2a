//! `halc bench --quick` runs end to end (debug build, under a minute) and writes a Markdown file
//! with every section of `BENCHMARKS.md`, the machine description and figures in each section.

use std::time::Duration;

use crate::support::*;
use halc_tools::bench::SECTION_HEADINGS;

#[test]
fn a_quick_bench_writes_a_markdown_file_with_every_section_and_its_figures() {
    let _timing = timing_lock();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench.md");
    let json = dir.path().join("bench.json");
    plant_sim_path();
    let mut cmd = halc();
    cmd.args(["bench", "--quick", "--out"])
        .arg(&out)
        .arg("--json")
        .arg(&json)
        .arg("--work-dir")
        .arg(dir.path().join("runs"));
    let output = output_within(cmd, Duration::from_secs(240));
    assert_exit(&output, 0);
    let text = std::fs::read_to_string(&out).unwrap();
    let mut at = 0;
    for heading in SECTION_HEADINGS {
        let found = text[at..]
            .find(&format!("\n{heading}\n"))
            .unwrap_or_else(|| panic!("`{heading}` missing or out of order in:\n{text}"));
        at += found + heading.len();
    }
    assert!(text.starts_with("# halc benchmarks\n"), "{text}");
    for needle in ["PREEMPT_RT", "online CPUs", "Kernel", "quick mode", "ratio"] {
        assert!(text.contains(needle), "`{needle}` missing in:\n{text}");
    }
    // The raw figures: every measured distribution has samples.
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["quick"], true);
    assert_eq!(
        v["lateness"]["halc"]["wake_vs_due"]["n"],
        v["scale"]["lateness_samples"]
    );
    assert_eq!(
        v["round_trip"]["product"]["round_trip"]["n"],
        v["scale"]["round_trips"]
    );
    assert_eq!(v["round_trip"]["bare"]["n"], v["scale"]["round_trips"]);
    assert_eq!(
        v["compute"]["cycle_step"]["n"],
        v["scale"]["compute_cycles"]
    );
    assert!(v["speed"]["sim"]["wall_s"].as_f64().unwrap() > 0.0);
    assert_eq!(
        v["compute"]["plant_step"]["n"],
        v["scale"]["compute_cycles"]
    );
    // Section 7 from the checkout's configs: the paper arm, the UR5 and the Panda.
    let rows = v["arms"]["rows"].as_array().unwrap();
    let sizes: Vec<_> = rows
        .iter()
        .map(|r| {
            (
                r["dof"].as_u64().unwrap(),
                r["parameters"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(sizes, [(2, 5), (6, 36), (7, 43)]);
    for row in rows {
        assert_eq!(
            row["compute"]["cycle_step"]["n"],
            v["scale"]["compute_cycles"]
        );
        assert!(row["sim"]["wall_s"].as_f64().unwrap() > 0.0);
    }
    assert!(rows[0]["kernels"].is_null());
    assert_eq!(
        rows[2]["kernels"]["regressor_base"]["n"],
        v["scale"]["compute_cycles"]
    );
    assert_eq!(v["arms"]["fast"]["dof"], 7);
    assert_eq!(v["arms"]["fast"]["drops"][0], 0);
    assert!(text.contains("## 7. Arm size"), "{text}");
    assert_eq!(v["recording"]["on"]["controller_drops"], 0);
    assert_eq!(v["recording"]["on"]["plant_drops"], 0);
    assert!(v["recording"]["off"]["plant_drops"].is_null());
    assert!(
        !dir.path().join("runs").exists(),
        "the runs' directory is deleted without --keep-runs"
    );
}
