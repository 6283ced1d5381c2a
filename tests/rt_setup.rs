//! RT set-up on this machine: optional settings are applied or warned about (naming the setting and
//! the errno), required impossible settings are errors naming the setting, and what is reported as
//! obtained matches what the kernel reports.

use std::io::Write;
use std::sync::{Arc, Mutex};

use halc::rt::{apply_rt_settings, RtObtained, RtSettings, RtSetupError, SchedPolicy};

use crate::support;

/// A `tracing` writer that keeps what is logged, to check the warnings.
#[derive(Clone, Default)]
struct Captured(Arc<Mutex<Vec<u8>>>);

impl Write for Captured {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Runs `f` on a fresh thread (so RT settings do not leak into the harness) with its logs captured.
fn on_fresh_thread<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> (T, String) {
    let out = Captured::default();
    let writer = out.clone();
    let result = std::thread::spawn(move || {
        let subscriber = tracing_subscriber::fmt()
            .with_writer(move || writer.clone())
            .with_ansi(false)
            .finish();
        tracing::subscriber::with_default(subscriber, f)
    })
    .join()
    .unwrap();
    let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
    (result, text)
}

#[test]
fn optional_settings_are_applied_or_warned_about_and_reported_as_obtained() {
    // `lock_memory` is process-wide (mlockall).
    if !support::in_own_process(
        module_path!(),
        "optional_settings_are_applied_or_warned_about_and_reported_as_obtained",
    ) {
        return;
    }
    let ((obtained, current), logs) = on_fresh_thread(|| {
        let obtained = apply_rt_settings(&RtSettings {
            scheduler: SchedPolicy::Fifo,
            priority: 80,
            lock_memory: true,
            cpu: Some(0),
            timer_slack_ns: Some(1_000),
            ..RtSettings::default()
        })
        .unwrap();
        (obtained, RtObtained::current())
    });
    println!("obtained {}", serde_json::to_string(&obtained).unwrap());
    print!("{logs}");
    assert_eq!(
        obtained, current,
        "obtained must be what the kernel reports"
    );
    match obtained.policy {
        SchedPolicy::Fifo => assert_eq!(obtained.priority, 80),
        SchedPolicy::Other => assert!(logs.contains("setting=\"scheduler\""), "{logs}"),
    }
    if !obtained.locked {
        assert!(logs.contains("setting=\"lock_memory\""), "{logs}");
    }
    match obtained.cpu {
        Some(cpu) => assert_eq!(cpu, 0),
        None => assert!(logs.contains("setting=\"cpu\""), "{logs}"),
    }
}

#[test]
fn an_optional_impossible_cpu_is_a_warning_naming_the_setting_and_errno() {
    let (obtained, logs) = on_fresh_thread(|| {
        apply_rt_settings(&RtSettings {
            cpu: Some(999),
            ..RtSettings::default()
        })
    });
    let obtained = obtained.unwrap();
    print!("{logs}");
    assert_ne!(obtained.cpu, Some(999));
    assert!(logs.contains("WARN"), "{logs}");
    assert!(
        logs.contains("setting=\"cpu\"") && logs.contains("cpu=999"),
        "{logs}"
    );
    assert!(logs.contains("errno=22"), "EINVAL expected: {logs}");
}

#[test]
fn a_required_impossible_cpu_is_an_error_naming_the_setting() {
    let (result, _) = on_fresh_thread(|| {
        apply_rt_settings(&RtSettings {
            cpu: Some(999),
            require_cpu: true,
            ..RtSettings::default()
        })
    });
    let err = result.unwrap_err();
    assert_eq!(
        err,
        RtSetupError::Cpu {
            cpu: 999,
            errno: libc::EINVAL
        }
    );
    let msg = err.to_string();
    assert!(
        msg.contains("`cpu` = 999") && msg.contains("Invalid argument"),
        "{msg}"
    );
}

#[test]
fn a_required_invalid_fifo_priority_is_an_error_naming_the_scheduler() {
    let (result, _) = on_fresh_thread(|| {
        apply_rt_settings(&RtSettings {
            scheduler: SchedPolicy::Fifo,
            priority: 100,
            require_scheduler: true,
            ..RtSettings::default()
        })
    });
    let err = result.unwrap_err();
    assert!(
        matches!(
            err,
            RtSetupError::Scheduler {
                policy: SchedPolicy::Fifo,
                priority: 100,
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("`scheduler`"), "{err}");
}
