//! The integration tests, in one test binary (`[[test]] tests` in Cargo.toml, `autotests =
//! false`): every file of `tests/` is a module of it, the support modules are declared once, and
//! the one global allocator is `alloc_support`'s counting allocator. One binary instead of one per
//! file saves linking iceoryx2, mcap and the rest about forty times over.
//!
//! The tests share one process (two test threads by default): `support::timing_lock` keeps the
//! timing-sensitive tests from overlapping each other, and `support::in_own_process` runs the
//! tests that change process-wide state (mlockall) in a child process of their own.
//!
//! Run one file's tests with `cargo test --test tests cli::` (a name filter); helper processes of
//! the tests run this binary on one test with `--exact module::test`.

mod alloc_support;
mod arm_support;
mod device_support;
mod faults_support;
mod log_support;
mod record_support;
mod support;

#[global_allocator]
static GLOBAL: alloc_support::Counting = alloc_support::Counting;

mod changes_replay;
mod cli;
mod cli_logs;
mod config_errors;
mod config_fuzz;
mod conformance;
mod conformance_bridge;
mod contract_drive_server;
mod contract_endpoints;
mod contract_latency;
mod contract_no_alloc;
mod ctl;
mod cycle_no_alloc;
mod docs_only_drive;
mod drive_description;
mod ethercat_bridge;
mod faults_bad_command;
mod faults_bad_state;
mod faults_event_codes;
mod faults_kill;
mod faults_logs;
mod faults_monitors;
mod faults_permissions;
mod faults_restart;
mod faults_signals;
mod faults_startup;
mod law_no_alloc;
mod live_parameters;
mod live_view;
mod lockstep_equivalence;
mod loop_jitter;
mod loop_jitter_bench;
mod model_cli;
mod paper_claims;
mod paper_fixture;
mod plant_no_alloc;
mod plant_sim;
mod plot_log;
mod record_corrupt;
mod record_layout;
mod record_no_alloc;
mod record_python;
mod record_ring_overflow;
mod record_roundtrip;
mod record_sigkill;
mod recording;
mod replay;
mod report_log;
mod rt_no_alloc;
mod rt_real_clock;
mod rt_setup;
mod sim_cli;
mod startup;
mod urdf_arm;
mod urdf_arm_sizes;
mod urdf_dynamics;
mod urdf_subset;

/// With `autotests = false`, a file added to `tests/` is built only once it is declared above.
#[test]
fn every_file_in_tests_is_a_module_of_the_harness() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests");
    let harness = std::fs::read_to_string(dir.join("tests.rs")).unwrap();
    let mut missing = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        let Some(module) = name.strip_suffix(".rs") else {
            continue;
        };
        let declared = format!("mod {module};");
        if module != "tests" && !harness.lines().any(|l| l == declared) {
            missing.push(name);
        }
    }
    assert!(
        missing.is_empty(),
        "tests/tests.rs does not declare {missing:?} (add `mod NAME;` for each)"
    );
}
