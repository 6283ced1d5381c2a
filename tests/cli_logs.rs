//! `halc report`, `halc plot` and `halc compare` through the real binary: good logs exit 0,
//! crashed logs give the report with a warning (exit 0), and empty, cut, foreign or non-MCAP files
//! exit 2 with one line naming the file, never a panic.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use crate::log_support::*;
use halc::control::ControllerKind;

fn halc(args: &[&str]) -> Output {
    Command::new(crate::support::halc_path())
        .args(args)
        .env_remove("RUST_LOG")
        .output()
        .expect("run halc")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A 6 s hybrid log and its run report, written once for this file.
fn good_log() -> &'static (PathBuf, String) {
    static LOG: OnceLock<(PathBuf, String)> = OnceLock::new();
    LOG.get_or_init(|| {
        let dir = scratch_dir("cli_logs_good");
        let (path, log) = sim_log(&paper(ControllerKind::Hybrid, 6.0), &dir, "run.mcap", true);
        (path, serde_json::to_string(&log.report).unwrap())
    })
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Runs report and plot on `file`: both exit 2, print one `error:` line naming it, no panic.
fn assert_refused(file: &Path, what: &str) {
    for sub in ["report", "plot"] {
        let out = halc(&[sub, s(file)]);
        let err = text(&out.stderr);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{sub} {}: {err}",
            file.display()
        );
        assert_eq!(err.lines().count(), 1, "{sub}: one line: {err}");
        assert!(err.starts_with("error: "), "{sub}: {err}");
        assert!(err.contains(s(file)), "{sub} names the file: {err}");
        assert!(err.contains(what), "{sub} says `{what}`: {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(out.stdout.is_empty(), "{sub}: nothing on stdout");
    }
}

#[test]
fn report_and_plot_of_an_empty_file_exit_2_naming_it() {
    let dir = scratch_dir("cli_empty");
    let file = dir.join("empty.mcap");
    std::fs::write(&file, b"").unwrap();
    assert_refused(&file, "empty");
}

#[test]
fn report_and_plot_of_a_non_mcap_file_exit_2() {
    let dir = scratch_dir("cli_not_mcap");
    let file = dir.join("notes.mcap");
    std::fs::write(&file, "this is a text file, not a log\n").unwrap();
    assert_refused(&file, "not an MCAP file");
}

#[test]
fn report_and_plot_of_a_missing_file_exit_2() {
    assert_refused(Path::new("/nonexistent/dir/run.mcap"), "cannot read");
}

#[test]
fn report_and_plot_of_a_log_cut_inside_its_first_records_exit_2() {
    let dir = scratch_dir("cli_cut_early");
    for (i, len) in [10usize, 40, 200].into_iter().enumerate() {
        let file = dir.join(format!("cut{i}.mcap"));
        let bytes = std::fs::read(&good_log().0).unwrap();
        std::fs::write(&file, &bytes[..len]).unwrap();
        for sub in ["report", "plot"] {
            let out = halc(&[sub, s(&file)]);
            let err = text(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{sub} cut at {len}: {err}");
            assert!(err.lines().last().unwrap().contains(s(&file)), "{err}");
            assert!(!err.contains("panicked"), "{err}");
        }
    }
}

#[test]
fn report_and_plot_of_a_foreign_mcap_file_exit_2() {
    let dir = scratch_dir("cli_foreign");
    let file = dir.join("foreign.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(&file).unwrap(),
    ))
    .unwrap();
    let ch = w
        .add_channel(0, "/camera/image", "json", &Default::default())
        .unwrap();
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: ch,
            sequence: 0,
            log_time: 1,
            publish_time: 1,
        },
        b"{}",
    )
    .unwrap();
    w.finish().unwrap();
    drop(w);
    assert_refused(&file, "not a halc log");
}

#[test]
fn report_json_through_the_cli_equals_the_run_report_of_the_run() {
    let (path, report) = good_log();
    let out = halc(&["report", s(path), "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(out.stderr.is_empty(), "no warnings: {}", text(&out.stderr));
    assert_eq!(text(&out.stdout).trim_end(), report);
}

#[test]
fn report_of_a_crashed_log_prints_the_report_and_warns_on_stderr_with_exit_0() {
    let dir = scratch_dir("cli_crashed");
    let file = dir.join("crashed.mcap");
    truncated_copy(&good_log().0, &file, 0.7);
    let out = halc(&["report", s(&file)]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(err.lines().all(|l| l.starts_with("warning: ")), "{err}");
    assert!(err.contains("not finalised"), "{err}");
    assert!(
        text(&out.stdout).starts_with("controller hybrid: "),
        "{}",
        text(&out.stdout)
    );
    let out = halc(&["plot", s(&file), "--out", s(&dir.join("plots"))]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("warning: "), "plot warns too");
}

#[test]
fn plot_writes_its_figures_next_to_the_log_by_default() {
    let dir = scratch_dir("cli_plot_default");
    let log = dir.join("run-7.mcap");
    std::fs::copy(&good_log().0, &log).unwrap();
    let out = halc(&["plot", s(&log)]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let listed: Vec<String> = text(&out.stdout).lines().map(str::to_string).collect();
    // Two files per figure and the Foxglove layout.
    assert_eq!(listed.len(), 11, "{listed:?}");
    for stem in halc_tools::plot::FIGURE_STEMS {
        for ext in ["png", "svg"] {
            let file = dir.join("run-7-plots").join(format!("{stem}.{ext}"));
            assert!(file.is_file(), "{}", file.display());
            assert!(listed.contains(&file.display().to_string()));
        }
    }
}

#[test]
fn report_of_a_plant_log_prints_the_plant_figures_and_plot_refuses_it() {
    let dir = scratch_dir("cli_plant");
    let file = dir.join("plant.mcap");
    plant_log(&file, 500);
    let out = halc(&["report", s(&file), "--json"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (v["role"].as_str(), v["steps"].as_u64()),
        (Some("plant"), Some(500))
    );
    let out = halc(&["plot", s(&file)]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("is a plant log"));
}

#[test]
fn compare_prints_one_table_of_the_four_controllers_and_writes_its_figure() {
    let dir = scratch_dir("cli_compare");
    let out = halc(&["compare", "--duration", "4", "--json", "--out", s(&dir)]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let kinds: Vec<&str> = v["controllers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["controller"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["pd", "adaptive", "learning", "hybrid"]);
    assert!(dir.join("compare_error_envelope.png").is_file());
    let out = halc(&["compare", "--duration=0"]);
    assert_eq!(
        out.status.code(),
        Some(2),
        "a bad duration is a config error"
    );
    assert!(
        text(&out.stderr).contains("duration"),
        "{}",
        text(&out.stderr)
    );
}

/// Runs `halc <sub> <file>` with a time limit and a 2 GiB address-space limit, so a reader that
/// blocks or reads without end fails the test instead of hanging it or filling the memory.
fn halc_limited(sub: &str, file: &Path) -> Output {
    use std::os::unix::process::CommandExt as _;
    let mut cmd = Command::new(crate::support::halc_path());
    cmd.arg(sub).arg(file).env_remove("RUST_LOG");
    // SAFETY: setrlimit is async-signal-safe; the closure touches nothing else.
    unsafe {
        cmd.pre_exec(|| {
            let limit = libc::rlimit {
                rlim_cur: 2 << 30,
                rlim_max: 2 << 30,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    crate::support::output_within(cmd, std::time::Duration::from_secs(30))
}

#[test]
fn report_replay_and_plot_refuse_a_fifo_and_dev_zero_at_once_naming_them() {
    let dir = scratch_dir("cli_not_a_file");
    let fifo = dir.join("log.mcap");
    let c_path = std::ffi::CString::new(s(&fifo)).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c_path.as_ptr(), 0o600) }, 0, "mkfifo");
    let link = dir.join("link-to-fifo.mcap");
    std::os::unix::fs::symlink(&fifo, &link).unwrap();
    let zero = Path::new("/dev/zero");
    for (file, what) in [
        (fifo.as_path(), "is a FIFO (named pipe), not a regular file"),
        (link.as_path(), "is a FIFO (named pipe), not a regular file"),
        (zero, "is a character device, not a regular file"),
        (dir.as_path(), "is a directory, not a regular file"),
    ] {
        for sub in ["report", "replay", "plot"] {
            let out = halc_limited(sub, file);
            let err = text(&out.stderr);
            assert_eq!(
                out.status.code(),
                Some(2),
                "{sub} {}: {err}",
                file.display()
            );
            assert_eq!(err.lines().count(), 1, "{sub}: one line: {err}");
            assert!(err.starts_with("error: "), "{sub}: {err}");
            assert!(err.contains(s(file)), "{sub} names the path: {err}");
            assert!(err.contains(what), "{sub} says `{what}`: {err}");
            assert!(out.stdout.is_empty(), "{sub}: nothing on stdout");
        }
    }
    // A symlink to a log is followed.
    let good = dir.join("link-to-good.mcap");
    std::os::unix::fs::symlink(&good_log().0, &good).unwrap();
    let out = halc(&["report", s(&good)]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
}
