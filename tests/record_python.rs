//! Independent-tooling check of the schemas and CDR encoding: Python's `mcap` +
//! `mcap-ros2-support` decode a controller log (finished and crashed) and give back the exact
//! doubles written. Needs those packages (`pip install mcap mcap-ros2-support matplotlib`);
//! set `HALC_PYTHON` to pick the interpreter. Ignored by default for that reason:
//! `cargo test --test tests record_python -- --ignored`.

use std::process::Command;

use crate::record_support::*;
use halc::record::{ControllerCycleRecord, RecordWriter};

fn python() -> String {
    std::env::var("HALC_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

fn script() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/plot_log.py")
}

/// Runs the example on `log` and returns the per-cycle error bits it printed.
/// `png: None` skips the figure (random-bit test values cannot be plotted).
fn python_error_bits(
    log: &std::path::Path,
    png: Option<&std::path::Path>,
    n: usize,
) -> Vec<(u64, Vec<u64>)> {
    let mut cmd = Command::new(python());
    cmd.arg(script()).arg(log).arg("--dump").arg(n.to_string());
    match png {
        Some(png) => cmd.arg("--out").arg(png),
        None => cmd.arg("--no-plot"),
    };
    let out = cmd.output().expect("run python");
    assert!(
        out.status.success(),
        "plot_log.py failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    println!("{}", stdout.lines().next().unwrap_or(""));
    stdout
        .lines()
        .filter_map(|l| l.strip_prefix("cycle "))
        .map(|l| {
            let mut it = l.split_whitespace();
            let k = it.next().unwrap().parse().unwrap();
            let bits = it.map(|b| u64::from_str_radix(b, 16).unwrap()).collect();
            (k, bits)
        })
        .collect()
}

#[test]
#[ignore = "needs python3 with the mcap, mcap-ros2-support and matplotlib packages"]
fn python_mcap_tooling_decodes_the_controller_log_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("controller.mcap");
    let (mut rec, handle) =
        RecordWriter::spawn::<ControllerCycleRecord>(&path, options(4096), meta(2, 5)).unwrap();
    let mut rng = rng(99);
    let written: Vec<_> = (0..2000)
        .map(|k| controller_record(&mut rng, k, 2, 5, 2_000_000_000))
        .collect();
    for r in &written {
        assert!(rec.push(*r));
    }
    handle.finish(Some("{}".into())).unwrap();

    let rows = python_error_bits(&path, None, 2000);
    assert_eq!(rows.len(), 2000);
    for (k, bits) in rows {
        let r = &written[k as usize];
        let expected: Vec<u64> = r.error[..2].iter().map(|x| x.to_bits()).collect();
        assert_eq!(bits, expected, "cycle {k}");
    }
}

#[test]
#[ignore = "needs python3 with the mcap, mcap-ros2-support and matplotlib packages"]
fn python_mcap_tooling_reads_a_log_whose_writer_never_finished() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("crashed.mcap");
    let (mut rec, handle) =
        RecordWriter::spawn::<ControllerCycleRecord>(&path, options(4096), meta(2, 5)).unwrap();
    let mut rng = rng(5);
    for k in 0..500u64 {
        // Smooth, plottable values.
        let mut r = controller_record(&mut rng, k, 2, 5, 2_000_000_000);
        r.error[0] = (k as f64 * 0.01).sin() * 1e-3;
        r.error[1] = (k as f64 * 0.02).cos() * 2e-3;
        assert!(rec.push(r));
    }
    // Let the writer close a few chunks, then copy the file as a crash would leave it.
    std::thread::sleep(std::time::Duration::from_millis(400));
    let crashed = dir.path().join("copy.mcap");
    std::fs::copy(&path, &crashed).unwrap();
    handle.finish(None).unwrap();

    let png = dir.path().join("crashed-error.png");
    let rows = python_error_bits(&crashed, Some(&png), 10);
    assert_eq!(rows.len(), 10);
    assert_eq!(rows[0].0, 0);
    assert_eq!(rows[3].1[1], ((3.0f64 * 0.02).cos() * 2e-3).to_bits());
    assert!(
        std::fs::metadata(&png).unwrap().len() > 10_000,
        "figure written"
    );
}
