//! SIGINT / SIGTERM: the first asks for an orderly stop, the second forces a quick exit.

use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);
static SIGNALS: AtomicU32 = AtomicU32::new(0);

/// Exit code of a forced exit after a second signal (128 + SIGINT).
pub const EXIT_FORCED: i32 = 130;

/// Installs the handler (once) and returns the stop flag the run polls.
///
/// The first signal sets the flag: the loop commands torque-off and finalises its log. A second
/// signal exits at once; the log stays readable because chunks are written whole.
pub fn stop_flag() -> &'static AtomicBool {
    static INSTALLED: std::sync::Once = std::sync::Once::new();
    INSTALLED.call_once(|| {
        let result = ctrlc::set_handler(|| {
            if SIGNALS.fetch_add(1, Ordering::SeqCst) == 0 {
                STOP.store(true, Ordering::SeqCst);
            } else {
                std::process::exit(EXIT_FORCED);
            }
        });
        if let Err(e) = result {
            tracing::warn!("cannot install the SIGINT/SIGTERM handler: {e}");
        }
    });
    &STOP
}
