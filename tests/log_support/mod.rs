//! Shared helpers of the log-consumer tests (`report_log`, `plot_log`, `cli_logs`): paper
//! experiments and controller logs written through the real recorder by `write_sim_log`, kept
//! under Cargo's per-target temporary directory.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use halc::config::{Config, Overrides};
use halc::control::ControllerKind;
use halc::experiment::Experiment;
use halc_tools::report::{write_sim_log_with, SimLog, SimLogOptions};

/// The paper experiment with `kind` for `duration_s` [s].
pub fn paper(kind: ControllerKind, duration_s: f64) -> Experiment {
    let config = Config::paper_default()
        .with_overrides(&Overrides {
            controller: Some(kind),
            duration_s: Some(duration_s),
        })
        .expect("paper overrides are valid");
    Experiment::new(&config).expect("the paper experiment builds")
}

/// The paper experiment from edited TOML: `edit` rewrites the resolved paper config text.
pub fn paper_edited(edit: impl Fn(String) -> String) -> Experiment {
    let text = edit(Config::paper_default().to_toml_string().unwrap());
    let config = Config::from_toml_str(&text, "edited paper config").expect("edited config");
    Experiment::new(&config).expect("the edited experiment builds")
}

/// A fresh directory `<CARGO_TARGET_TMPDIR>/<name>`, emptied first.
pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Writes the sim log of `experiment` to `dir/<file>`.
pub fn sim_log(
    experiment: &Experiment,
    dir: &Path,
    file: &str,
    write_final_summary: bool,
) -> (PathBuf, SimLog) {
    let path = dir.join(file);
    let options = SimLogOptions {
        write_final_summary,
        ..SimLogOptions::default()
    };
    let log = write_sim_log_with(experiment, &path, &options).expect("the sim log is written");
    (path, log)
}

/// Copies the first `fraction` of `src`'s bytes to `dst` (a log cut off as by a crash).
pub fn truncated_copy(src: &Path, dst: &Path, fraction: f64) -> u64 {
    let bytes = std::fs::read(src).unwrap();
    let n = (bytes.len() as f64 * fraction) as usize;
    std::fs::write(dst, &bytes[..n]).unwrap();
    n as u64
}

/// Writes a small plant log (`steps` steps, commands every step) to `path`.
pub fn plant_log(path: &Path, steps: u64) {
    use halc::record::{LogLayout, PlantCycleRecord, RecordWriter, RecorderOptions, RunMetadata};
    let meta = RunMetadata::new(
        Config::paper_default().to_toml_string().unwrap(),
        LogLayout {
            dof: 2,
            n_params: 0,
        },
    );
    let (mut rec, handle) =
        RecordWriter::spawn::<PlantCycleRecord>(path, RecorderOptions::default(), meta).unwrap();
    for seq in 0..steps {
        let mut s = PlantCycleRecord::zeroed(2);
        s.seq = seq;
        s.stamp_ns = 1_000_000_000 + seq * 1_000_000;
        s.wake_ns = s.stamp_ns;
        s.fresh_command = true;
        while rec.free_slots() == 0 {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        assert!(rec.push(s));
    }
    handle.finish(None).unwrap();
}
