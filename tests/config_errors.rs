//! Bad configs through the real binary: `halc check-config --config <file>` must exit 2 with one
//! line on stderr naming the file, the dotted key and the reason.
//!
//! Each case edits `config/paper.toml` in one place (so the rest of the file stays valid and the
//! error found is the one the case is about) and writes the result to a temporary file.

use crate::support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const PAPER: &str = include_str!("../config/paper.toml");

/// How a case derives its file from `config/paper.toml`.
enum Edit {
    /// Replace the first occurrence of the text (which must occur).
    Replace(&'static str, &'static str),
    /// Put the text in front of the file (top-level keys).
    Prepend(&'static str),
    /// Append the text to the file (it lands in the last table, `[record]`).
    Append(&'static str),
}

fn edited(edit: &Edit) -> String {
    match edit {
        Edit::Replace(from, to) => {
            assert!(PAPER.contains(from), "config/paper.toml lacks {from:?}");
            PAPER.replacen(from, to, 1)
        }
        Edit::Prepend(text) => format!("{text}{PAPER}"),
        Edit::Append(text) => format!("{PAPER}{text}"),
    }
}

fn check_config(path: &Path) -> Output {
    Command::new(support::halc_path())
        .arg("check-config")
        .arg("--config")
        .arg(path)
        .env_remove("RUST_LOG")
        .output()
        .expect("run halc")
}

/// Writes `text` to `<tempdir>/<name>.toml` and returns the directory (kept alive) and the path.
fn write_config(name: &str, text: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join(format!("{name}.toml"));
    std::fs::write(&path, text).expect("write config");
    (dir, path)
}

/// Runs a config and returns its single stderr line, after asserting exit code 2 and no stdout.
fn rejection(name: &str, text: &str) -> (String, String) {
    let (_dir, path) = write_config(name, text);
    let out = check_config(&path);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{name}: exit code; stderr: {stderr}"
    );
    assert!(out.stdout.is_empty(), "{name}: nothing on stdout");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{name}: one stderr line, got {stderr:?}");
    (lines[0].to_owned(), path.display().to_string())
}

fn assert_rejected(name: &str, edit: Edit, key: &str, reason: &str) {
    let text = edited(&edit);
    assert_ne!(text, PAPER, "{name}: the edit changes the file");
    let (line, path) = rejection(name, &text);
    assert!(
        line.contains(&path),
        "{name}: names the file {path}: {line}"
    );
    assert!(
        line.contains(&format!(" {key}: ")),
        "{name}: names the key {key}: {line}"
    );
    assert!(
        line.contains(reason),
        "{name}: gives the reason {reason:?}: {line}"
    );
}

/// One test per kind of bad config: `name, edit => key, reason`.
macro_rules! bad_configs {
    ($($name:ident: $edit:expr => $key:expr, $reason:expr;)+) => {
        $(
            #[test]
            fn $name() {
                assert_rejected(stringify!($name), $edit, $key, $reason);
            }
        )+
    };
}

use Edit::{Append, Prepend, Replace};

bad_configs! {
    an_unknown_top_level_key_is_rejected:
        Prepend("colour = \"red\"\n") => "colour", "unknown key";
    an_unknown_key_in_a_table_is_rejected:
        Replace("beta = 0.5\n", "beta = 0.5\nbetta = 0.4\n") => "controller.betta", "unknown key";
    an_unknown_key_in_a_nested_table_is_rejected:
        Replace("priority = 79\n", "priority = 79\nnice = 5\n") => "plant.rt.nice", "unknown key";
    an_unknown_key_in_a_trajectory_segment_is_rejected:
        Replace("shape = \"paper-q1\"\n", "shape = \"paper-q1\"\nphase = 0.5\n")
        => "trajectory.joint[0].segment[0].phase", "unknown key";
    a_string_where_a_number_belongs_is_rejected:
        Replace("duration_s = 120.0", "duration_s = \"long\"") => "run.duration_s", "wrong type";
    a_scalar_where_a_vector_belongs_is_rejected:
        Replace("alpha = [3.0, 3.0]", "alpha = 3.0") => "controller.alpha", "wrong type";
    a_string_where_a_bool_belongs_is_rejected:
        Replace("enabled = true", "enabled = \"yes\"") => "record.enabled", "wrong type";
    a_negative_count_is_rejected:
        Replace("chunk_ms = 100", "chunk_ms = -1") => "record.chunk_ms", "invalid value";
    a_segment_without_period_s_is_rejected:
        Replace("start_s = 60.0\nperiod_s = 4.0\n", "start_s = 60.0\n")
        => "trajectory.joint[1].segment[1].period_s", "missing required key";
    a_joint_without_a_name_is_rejected:
        Replace("name = \"joint2\"\n", "") => "trajectory.joint[1].name", "missing required key";
    beta_of_zero_is_rejected:
        Replace("beta = 0.5", "beta = 0.0") => "controller.beta", "must be in (0, 1), got 0";
    beta_of_one_is_rejected:
        Replace("beta = 0.5", "beta = 1.0") => "controller.beta", "must be in (0, 1), got 1";
    a_negative_gain_is_rejected:
        Replace("k = [3.0, 3.0]", "k = [3.0, -3.0]") => "controller.k[1]", "must be > 0, got -3";
    a_zero_adaptation_gain_is_rejected:
        Replace("k_a = [0.01, 0.01,", "k_a = [0.01, 0.0,") => "controller.k_a[1]", "must be > 0, got 0";
    a_zero_torque_rate_limit_is_rejected:
        Replace("torque_rate_limit_nm_s = [5000.0, 5000.0]", "torque_rate_limit_nm_s = [0.0, 5000.0]")
        => "safety.torque_rate_limit_nm_s[0]", "must be > 0, got 0";
    a_torque_rate_limit_of_the_wrong_length_is_rejected:
        Replace("torque_rate_limit_nm_s = [5000.0, 5000.0]", "torque_rate_limit_nm_s = [5000.0]")
        => "safety.torque_rate_limit_nm_s", "must have 2 entries";
    a_negative_saturation_limit_is_rejected:
        Replace("saturation_limit_s = 0.5", "saturation_limit_s = -1.0")
        => "safety.saturation_limit_s", "must be > 0, got -1";
    a_nan_parameter_norm_limit_is_rejected:
        Replace("# theta_norm_limit = 1.0", "theta_norm_limit = nan")
        => "safety.theta_norm_limit", "must be finite, got NaN";
    a_nan_gain_is_rejected:
        Replace("alpha = [3.0, 3.0]", "alpha = [nan, 3.0]") => "controller.alpha[0]", "must be finite, got NaN";
    an_infinite_length_is_rejected:
        Replace("l1_m = 0.4", "l1_m = inf") => "robot.two_link.l1_m", "must be finite, got inf";
    a_negative_infinite_estimate_is_rejected:
        Replace("theta_hat0 = [0.0, 0.0,", "theta_hat0 = [0.0, -inf,")
        => "controller.theta_hat0[1]", "must be finite, got -inf";
    a_per_joint_vector_of_the_wrong_length_is_rejected:
        Replace("k_l = [2.9, 2.9]", "k_l = [2.9, 2.9, 2.9]") => "controller.k_l", "must have 2 entries";
    a_per_parameter_vector_of_the_wrong_length_is_rejected:
        Replace("k_a = [0.01, 0.01, 0.01, 0.01, 0.01]", "k_a = [0.01, 0.01, 0.01, 0.01]")
        => "controller.k_a", "must have 5 entries";
    gains_violating_condition_26_are_rejected_naming_the_joint:
        Replace("k_l = [2.9, 2.9]", "k_l = [2.9, 3.5]")
        => "controller.k_l[1]", "condition (26) K - K_l/(2 beta) > 0 fails for joint 1 (joint2): 3 - 3.5/(2*0.5) = -0.5";
    a_negative_duration_is_rejected:
        Replace("duration_s = 120.0", "duration_s = -5.0") => "run.duration_s", "must be > 0, got -5";
    a_deadline_of_a_whole_period_is_rejected:
        Replace("deadline_us = 500", "deadline_us = 1000") => "loop.deadline_us", "must be below the control period";
    a_spin_tail_beyond_the_period_is_rejected:
        Replace("spin_tail_us = 0", "spin_tail_us = 2000") => "loop.spin_tail_us", "must be below the control period";
    a_rate_without_an_integer_nanosecond_period_is_rejected:
        Replace("rate_hz = 1000.0", "rate_hz = 3000.0") => "loop.rate_hz", "whole number of nanoseconds";
    priority_zero_is_rejected:
        Replace("priority = 80", "priority = 0") => "rt.priority", "must be in [1, 99], got 0";
    priority_one_hundred_is_rejected:
        Replace("priority = 79", "priority = 100") => "plant.rt.priority", "must be in [1, 99], got 100";
    an_unknown_scheduler_is_rejected:
        Replace("scheduler = \"fifo\"", "scheduler = \"rr\"") => "rt.scheduler", "unknown value \"rr\"";
    a_robot_name_with_a_space_is_rejected:
        Replace("name = \"paper-arm\"", "name = \"paper arm\"") => "robot.name", "[A-Za-z0-9_-]";
    a_robot_name_longer_than_32_characters_is_rejected:
        Replace("name = \"paper-arm\"", "name = \"a-robot-name-of-thirty-three-chars\"") => "robot.name", "1 to 32 characters";
    a_period_that_is_not_a_whole_number_of_samples_is_rejected:
        Replace("period_s = 4.0\nshape = \"paper-q1\"", "period_s = 2.0005\nshape = \"fourier\"\nsin = [0.5]")
        => "trajectory.joint[0].segment[0].period_s", "whole number of control periods";
    a_segment_start_between_samples_is_rejected:
        Replace("start_s = 60.0", "start_s = 60.0005") => "trajectory.joint[1].segment[1].start_s", "whole number of control periods";
    unsorted_segment_starts_are_rejected:
        Replace("start_s = 60.0", "start_s = 0.0") => "trajectory.joint[1].segment[1].start_s", "strictly increase";
    a_first_segment_not_at_zero_is_rejected:
        Replace("start_s = 0.0\nperiod_s = 4.0", "start_s = 1.0\nperiod_s = 4.0")
        => "trajectory.joint[0].segment[0].start_s", "the first segment must start at 0, got 1";
    a_trajectory_with_one_joint_is_rejected:
        Replace("[[trajectory.joint]]\nname = \"joint2\"\n\n[[trajectory.joint.segment]]\nstart_s = 0.0\nperiod_s = 3.0\nshape = \"paper-q2\"\n\n[[trajectory.joint.segment]]\nstart_s = 60.0\nperiod_s = 4.0\nshape = \"paper-q3\"\n", "")
        => "trajectory.joint", "must have 2 entries (one per joint of the two-link arm), got 1";
    duplicate_joint_names_are_rejected:
        Replace("name = \"joint2\"", "name = \"joint1\"") => "trajectory.joint[1].name", "must be unique";
    a_paper_shape_with_another_period_is_rejected:
        Replace("period_s = 3.0", "period_s = 2.0") => "trajectory.joint[1].segment[0].period_s", "fixed period of 3 s";
    an_unknown_shape_is_rejected:
        Replace("shape = \"paper-q3\"", "shape = \"paper-q4\"") => "trajectory.joint[1].segment[1].shape", "unknown value \"paper-q4\"";
    a_non_finite_fourier_coefficient_is_rejected:
        Replace("shape = \"paper-q1\"", "shape = \"fourier\"\ncos = [0.1, nan]")
        => "trajectory.joint[0].segment[0].cos[1]", "must be finite, got NaN";
    a_fourier_coefficient_on_a_paper_shape_is_rejected:
        Replace("shape = \"paper-q2\"\n", "shape = \"paper-q2\"\noffset = 0.1\n")
        => "trajectory.joint[1].segment[0].offset", "only belongs to shape = \"fourier\"";
    a_zero_plant_mass_is_rejected:
        Replace("m_kg = [0.2, 0.2]", "m_kg = [0.0, 0.2]") => "plant.two_link.m_kg[0]", "must be > 0, got 0";
    a_negative_plant_mass_is_rejected:
        Replace("m_kg = [0.2, 0.2]", "m_kg = [0.2, -0.2]") => "plant.two_link.m_kg[1]", "must be > 0, got -0.2";
    a_three_link_plant_arm_is_rejected:
        Replace("l_m = [0.4, 0.4]", "l_m = [0.4, 0.4, 0.4]") => "plant.two_link.l_m", "one per link of the two-link arm";
    a_negative_plant_gravity_is_rejected:
        Replace("# Gravity along -Y [m/s^2].\ngravity_m_s2 = 9.81\n\n[plant.rt]", "gravity_m_s2 = -1.0\n\n[plant.rt]")
        => "plant.two_link.gravity_m_s2", "must be >= 0, got -1";
    a_joint_name_longer_than_the_description_field_is_rejected:
        Replace("name = \"joint1\"", "name = \"a-joint-name-of-thirty-two-bytes\"")
        => "trajectory.joint[0].name", "must be at most 31 bytes";
    the_former_controller_l1_m_key_is_unknown:
        Replace("beta = 0.5\n", "beta = 0.5\nl1_m = 0.4\n") => "controller.l1_m", "unknown key";
    the_former_plant_mass_key_is_unknown:
        Replace("substeps = 1\n", "substeps = 1\nm_kg = [0.2, 0.2]\n") => "plant.m_kg", "unknown key";
    a_zero_watchdog_is_rejected:
        Replace("watchdog_ms = 100", "watchdog_ms = 0") => "plant.watchdog_ms", "must be >= 1, got 0";
    zero_substeps_are_rejected:
        Replace("substeps = 1", "substeps = 0") => "plant.substeps", "must be >= 1, got 0";
    negative_gravity_is_rejected:
        Replace("gravity_m_s2 = 9.81", "gravity_m_s2 = -9.81") => "robot.two_link.gravity_m_s2", "must be >= 0, got -9.81";
    an_unknown_controller_kind_is_rejected:
        Replace("kind = \"hybrid\"", "kind = \"pid\"") => "controller.kind", "unknown value \"pid\"";
    an_unknown_learning_filter_is_rejected:
        Replace("learning_filter = \"zero-phase-3\"", "learning_filter = \"zero-phase-5\"")
        => "controller.learning_filter", "unknown value \"zero-phase-5\"";
    an_unknown_startup_policy_is_rejected:
        Replace("startup = \"move-to-start\"", "startup = \"jump\"") => "safety.startup", "unknown value \"jump\"";
    a_zero_rotation_interval_is_rejected:
        Append("rotate_s = 0.0\n") => "record.rotate_s", "must be > 0, got 0";
    joints_on_the_two_link_arm_are_rejected:
        Replace("model = \"two-link\"\n", "model = \"two-link\"\njoints = [\"joint1\"]\n")
        => "robot.joints", "is only read with robot.model = \"urdf\"";
    held_positions_on_the_two_link_arm_are_rejected:
        Replace("model = \"two-link\"\n", "model = \"two-link\"\nheld = { joint2 = 0.5 }\n")
        => "robot.held", "is only read with robot.model = \"urdf\"";
    both_forms_of_the_position_limits_are_rejected_naming_both_keys:
        Replace("q_limit_rad = [3.5, 3.5]\n", "q_limit_rad = [3.5, 3.5]\nq_max_rad = [3.0, 3.0]\n")
        => "safety.q_limit_rad", "cannot be given with safety.q_max_rad";
    a_lower_position_bound_without_the_upper_is_rejected:
        Replace("q_limit_rad = [3.5, 3.5]\n", "q_min_rad = [-3.5, -1.0]\n")
        => "safety.q_max_rad", "is required with safety.q_min_rad";
    an_empty_position_interval_is_rejected:
        Replace("q_limit_rad = [3.5, 3.5]\n", "q_min_rad = [-3.5, 1.0]\nq_max_rad = [3.5, 1.0]\n")
        => "safety.q_max_rad[1]", "must be above safety.q_min_rad[1] = 1, got 1";
    a_position_interval_of_the_wrong_length_is_rejected:
        Replace("q_limit_rad = [3.5, 3.5]\n", "q_min_rad = [-3.5]\nq_max_rad = [3.5, 1.0]\n")
        => "safety.q_min_rad", "must have 2 entries";
    // Bounded resources (issue 14): every duration and count has an upper bound, named with the
    // key, so that no value makes a run allocate, hang or panic (src/config/bounds.rs).
    a_run_of_a_million_years_is_rejected:
        Replace("duration_s = 120.0", "duration_s = 1e12")
        => "run.duration_s", "must be <= 604800 (one week), got 1000000000000";
    a_ring_of_a_trillion_records_is_rejected:
        Replace("ring_capacity = 8192", "ring_capacity = 1000000000000")
        => "record.ring_capacity", "must be <= 262144";
    a_billion_substeps_are_rejected:
        Replace("substeps = 1", "substeps = 1000000000") => "plant.substeps", "must be <= 1000 (per period)";
    a_move_to_the_start_of_a_million_years_is_rejected:
        Replace("move_time_s = 2.0", "move_time_s = 1e12") => "safety.move_time_s", "must be <= 60 (one minute)";
    a_saturation_limit_beyond_a_minute_is_rejected:
        Replace("saturation_limit_s = 0.5", "saturation_limit_s = 1e300") => "safety.saturation_limit_s", "must be <= 60";
    the_largest_watchdog_is_rejected:
        Replace("watchdog_ms = 100", "watchdog_ms = 18446744073709551615")
        => "plant.watchdog_ms", "must be <= 60000 (one minute), got 18446744073709551615";
    a_huge_status_interval_is_rejected:
        Replace("status_interval_s = 1.0", "status_interval_s = 1e300") => "loop.status_interval_s", "must be <= 3600 (one hour)";
    a_huge_sync_interval_is_rejected:
        Replace("sync_interval_s = 2.0", "sync_interval_s = 1e300") => "record.sync_interval_s", "must be <= 3600 (one hour)";
    a_huge_rotation_interval_is_rejected:
        Append("rotate_s = 1e300\n") => "record.rotate_s", "must be <= 604800 (one week)";
    a_rotation_size_that_overflows_bytes_is_rejected:
        Append("rotate_mb = 18446744073709551615\n") => "record.rotate_mb", "must be <= 1000000 (1 TB)";
    a_chunk_of_a_billion_ms_is_rejected:
        Replace("chunk_ms = 100", "chunk_ms = 1000000000") => "record.chunk_ms", "must be <= 60000 (one minute)";
    a_rate_below_one_hertz_is_rejected:
        Replace("rate_hz = 1000.0", "rate_hz = 0.5") => "loop.rate_hz", "must be in [1, 100000] Hz, got 0.5";
    a_rate_above_100_khz_is_rejected:
        Replace("rate_hz = 1000.0", "rate_hz = 1000000.0") => "loop.rate_hz", "must be in [1, 100000] Hz";
    an_unbounded_miss_count_is_rejected:
        Replace("max_consecutive_misses = 80", "max_consecutive_misses = 4294967295")
        => "loop.max_consecutive_misses", "must be <= 1000000 (cycles)";
    an_unbounded_state_timeout_is_rejected:
        Replace("state_timeout_cycles = 50", "state_timeout_cycles = 4294967295")
        => "loop.state_timeout_cycles", "must be <= 1000000 (cycles)";
    a_timer_slack_of_seconds_is_rejected:
        Replace("timer_slack_ns = 1\n", "timer_slack_ns = 5000000000\n") => "rt.timer_slack_ns", "must be <= 1000000 (1 ms)";
    a_segment_starting_after_a_week_is_rejected:
        Replace("start_s = 60.0", "start_s = 1e300") => "trajectory.joint[1].segment[1].start_s", "must be <= 604800";
    a_period_longer_than_the_learning_memory_is_rejected:
        Replace("period_s = 4.0\nshape = \"paper-q1\"", "period_s = 1001.0\nshape = \"fourier\"\nsin = [0.5]")
        => "trajectory.joint[0].segment[0].period_s", "must be at most 1000000 control periods";
}

/// A segment with `n` Fourier sine terms, or `n` segments, in place of joint 1's single segment.
fn joint1_replaced(segments: &str) -> String {
    let from =
        "[[trajectory.joint.segment]]\nstart_s = 0.0\nperiod_s = 4.0\nshape = \"paper-q1\"\n";
    assert!(PAPER.contains(from));
    PAPER.replacen(from, segments, 1)
}

#[test]
fn a_fourier_series_of_100_000_terms_is_rejected_naming_the_key() {
    let terms = vec!["0.0"; 100_000].join(", ");
    let text = joint1_replaced(&format!(
        "[[trajectory.joint.segment]]\nstart_s = 0.0\nperiod_s = 4.0\nshape = \"fourier\"\nsin = [{terms}]\n"
    ));
    let (line, _) = rejection("fourier_terms", &text);
    assert!(
        line.contains(
            " trajectory.joint[0].segment[0].sin: must have at most 100 terms, got 100000"
        ),
        "{line}"
    );
    let terms = vec!["0.1"; 100].join(", ");
    let text = joint1_replaced(&format!(
        "[[trajectory.joint.segment]]\nstart_s = 0.0\nperiod_s = 4.0\nshape = \"fourier\"\ncos = [{terms}]\n"
    ));
    let (_dir, path) = write_config("fourier_100", &text);
    let out = check_config(&path);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn more_than_1000_segments_on_a_joint_are_rejected_naming_the_key() {
    let segments: String = (0..1001)
        .map(|i| format!("[[trajectory.joint.segment]]\nstart_s = {}.0\nperiod_s = 4.0\nshape = \"paper-q1\"\n", 4 * i))
        .collect();
    let (line, _) = rejection("segments", &joint1_replaced(&segments));
    assert!(
        line.contains(" trajectory.joint[0].segment: must have at most 1000 segments, got 1001"),
        "{line}"
    );
}

#[test]
fn a_trajectory_of_more_periods_than_the_summary_holds_is_rejected_naming_the_duration() {
    // A 2 ms Fourier period for a week: 302 400 000 periods of joint 1, beyond 1 000 000.
    let text = joint1_replaced(
        "[[trajectory.joint.segment]]\nstart_s = 0.0\nperiod_s = 0.002\nshape = \"fourier\"\nsin = [0.01]\n",
    )
    .replacen("duration_s = 120.0", "duration_s = 604800.0", 1);
    let (line, _) = rejection("summary_periods", &text);
    assert!(
        line.contains(" run.duration_s: gives joint \"joint1\" 302400000 trajectory periods, more than the 1000000"),
        "{line}"
    );
}

#[test]
fn a_week_long_run_is_accepted_and_checked_quickly_for_a_urdf_arm_too() {
    let week = "duration_s = 604800.0";
    let (_dir, path) = write_config("week", &PAPER.replacen("duration_s = 120.0", week, 1));
    let started = std::time::Instant::now();
    let out = check_config(&path);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // The URDF arm's trajectory is checked against its joint limits by sampling: one period
    // after the last segment start, not the whole week (6e8 cycles).
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/pendulum.toml");
    let text = std::fs::read_to_string(&fixture).unwrap();
    assert!(text.contains("duration_s = 3.0"));
    let urdf = fixture.with_file_name("arms/pendulum.urdf");
    let text = text.replacen("duration_s = 3.0", week, 1).replacen(
        "\"arms/pendulum.urdf\"",
        &format!("{:?}", urdf.display().to_string()),
        1,
    );
    let (_dir, path) = write_config("week-urdf", &text);
    let out = check_config(&path);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        started.elapsed() < std::time::Duration::from_secs(20),
        "took {:?}",
        started.elapsed()
    );
}

#[test]
fn an_asymmetric_position_interval_is_accepted_and_printed_as_the_interval() {
    let text = PAPER.replacen(
        "q_limit_rad = [3.5, 3.5]\n",
        "q_min_rad = [-3.5, -inf]\nq_max_rad = [3.5, 1.0]\n",
        1,
    );
    assert_ne!(text, PAPER);
    let (_dir, path) = write_config("interval", &text);
    let out = check_config(&path);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("q_min_rad = [-3.5, -inf]\n"), "{stdout}");
    assert!(stdout.contains("q_max_rad = [3.5, 1.0]\n"), "{stdout}");
    assert!(!stdout.contains("q_limit_rad"), "{stdout}");
}

#[test]
fn the_paper_config_is_printed_with_its_symmetric_position_limits() {
    let (_dir, path) = write_config("paper", PAPER);
    let out = check_config(&path);
    assert_eq!(out.status.code(), Some(0));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("[safety]\nq_limit_rad = [3.5, 3.5]\nqd_limit_rad_s = [30.0, 30.0]\n"),
        "{stdout}"
    );
    assert!(!stdout.contains("q_min_rad"), "{stdout}");
}

fn line_of(text: &str, needle: &str) -> usize {
    let offset = text.find(needle).expect("needle in text");
    text[..offset].matches('\n').count() + 1
}

#[test]
fn a_toml_syntax_error_names_the_file_and_line() {
    let text = edited(&Replace("beta = 0.5", "beta = = 0.5"));
    let (line, path) = rejection("syntax", &text);
    let at = format!("{path}:{}:", line_of(&text, "beta = = 0.5"));
    assert!(line.starts_with(&format!("error: {at}")), "{line}");
    assert!(line.contains("TOML syntax error"), "{line}");
}

#[test]
fn a_duplicate_key_is_a_syntax_error_on_its_line() {
    let text = edited(&Replace("beta = 0.5\n", "beta = 0.5\nbeta = 0.6\n"));
    let (line, path) = rejection("duplicate", &text);
    assert!(
        line.contains(&format!("{path}:{}:", line_of(&text, "beta = 0.6"))),
        "{line}"
    );
    assert!(line.contains("duplicate key"), "{line}");
}

#[test]
fn a_parse_error_names_the_line_of_the_value() {
    let text = edited(&Replace("duration_s = 120.0", "duration_s = \"long\""));
    let (line, path) = rejection("wrong-type-line", &text);
    let at = format!(
        "{path}:{}: run.duration_s:",
        line_of(&text, "duration_s = \"long\"")
    );
    assert!(line.contains(&at), "{line}");
}

#[test]
fn a_missing_file_is_rejected_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("absent.toml");
    let out = check_config(&path);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains(&format!("{}: cannot read config file", path.display())),
        "{stderr}"
    );
}

#[test]
fn unproven_gains_are_accepted_with_allow_unproven_gains() {
    let text = PAPER
        .replacen("k_l = [2.9, 2.9]", "k_l = [2.9, 3.5]", 1)
        .replacen(
            "allow_unproven_gains = false",
            "allow_unproven_gains = true",
            1,
        );
    let (_dir, path) = write_config("unproven", &text);
    let out = check_config(&path);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("k_l = [2.9, 3.5]"), "{stdout}");
    assert!(stdout.contains("allow_unproven_gains = true"), "{stdout}");
}
