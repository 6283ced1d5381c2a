//! iceoryx2's own log output.

/// Sets iceoryx2's log level from `IOX2_LOG_LEVEL`, defaulting to errors only: its warnings
/// (e.g. "no config file was loaded", expected here since halc uses the default iceoryx2
/// config) would otherwise clutter every process's stderr.
pub fn init_iceoryx2_logging() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}
