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
    // Section 5: one round of off / on / on + live, the live run watched by two clients that
    // each subscribed to every controller channel and received messages.
    let rounds = v["recording"]["rounds"].as_array().unwrap();
    assert_eq!(
        rounds.len(),
        v["scale"]["recording_rounds"].as_u64().unwrap() as usize
    );
    for round in rounds {
        for variant in ["off", "on", "live"] {
            assert!(
                round[variant]["timing"]["cycles"].as_u64().unwrap() > 0,
                "{round}"
            );
        }
        assert!(round["off"]["live"].is_null() && round["on"]["live"].is_null());
        let clients = round["live"]["live"]["clients"].as_array().unwrap();
        assert_eq!(clients.len(), 2, "{round}");
        for c in clients {
            assert_eq!(c["channels"], 6, "every controller channel: {c}");
            assert!(c["messages"].as_u64().unwrap() > 0, "{c}");
        }
    }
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
    for round in v["recording"]["rounds"].as_array().unwrap() {
        for variant in ["on", "live"] {
            assert_eq!(round[variant]["controller_drops"], 0, "{round}");
            assert_eq!(round[variant]["plant_drops"], 0, "{round}");
        }
        assert!(round["off"]["plant_drops"].is_null());
        // Counted, not required to be 0: a client starved by a loaded host loses its oldest.
        assert!(round["live"]["live"]["dropped"].is_u64(), "{round}");
    }
    assert!(
        !dir.path().join("runs").exists(),
        "the runs' directory is deleted without --keep-runs"
    );
}
