//! A change schedule (`halc sim --changes FILE`): changes at stated trajectory times.
//!
//! ```toml
//! [[change]]
//! at_s = 20.0                                   # applied before the cycle at this trajectory time
//! set = { "controller.k" = [3.5, 3.5], "controller.beta" = 0.6 }
//!
//! [[change]]
//! at_s = 30.0
//! switch_at_s = 32.0                            # optional: when a trajectory key switches
//! set = { "trajectory.joint[1].segment" = [{ start_s = 0.0, period_s = 4.0, shape = "paper-q3" }] }
//! ```
//!
//! The file's form is checked when it is read (errors name the entry, `change[1]`); the whole
//! schedule is validated and prepared, in order, before a run starts ([`crate::sim::check_schedule`]).

use std::path::Path;

use serde::Deserialize;
use thiserror::Error;

use super::request::{ChangeEdit, ChangeRequest, ChangeSource};
use crate::config::ConfigEdit;
use crate::trajectory::SwitchTime;

/// Why a schedule could not be read.
#[derive(Debug, Error)]
pub enum ScheduleError {
    /// The file could not be read.
    #[error("{origin}: cannot read the changes file: {source}")]
    Read {
        /// The path.
        origin: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Not TOML of the schedule's form.
    #[error("{origin}: {message}")]
    Parse {
        /// The path.
        origin: String,
        /// The parser's message.
        message: String,
    },
    /// An entry's values are wrong.
    #[error("{origin}: change[{index}]: {reason}")]
    Entry {
        /// The path.
        origin: String,
        /// The entry (0-based).
        index: usize,
        /// What is wrong.
        reason: String,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSchedule {
    #[serde(default)]
    change: Vec<RawEntry>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEntry {
    at_s: f64,
    #[serde(default)]
    switch_at_s: Option<f64>,
    set: toml::Table,
}

/// One scheduled change.
#[derive(Debug, Clone, PartialEq)]
pub struct ScheduledChange {
    /// The entry's index in the file (0-based), for messages.
    pub index: usize,
    /// Its trajectory time [s].
    pub at_s: f64,
    /// The trajectory cycle it is applied before (`round(at_s / dt)`).
    pub at_k: u64,
    /// The request.
    pub request: ChangeRequest,
}

/// The changes of a schedule, in time order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ChangeSchedule {
    /// The changes.
    pub changes: Vec<ScheduledChange>,
}

impl ChangeSchedule {
    /// Reads the schedule at `path` for a loop of period `dt_s` [s].
    pub fn load(path: &Path, dt_s: f64) -> Result<Self, ScheduleError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ScheduleError::Read {
            origin: origin.clone(),
            source,
        })?;
        Self::parse(&text, &origin, dt_s)
    }

    /// Parses a schedule's text; `origin` is named in errors.
    pub fn parse(text: &str, origin: &str, dt_s: f64) -> Result<Self, ScheduleError> {
        let raw: RawSchedule = toml::from_str(text).map_err(|e| ScheduleError::Parse {
            origin: origin.to_owned(),
            message: e.message().split_whitespace().collect::<Vec<_>>().join(" "),
        })?;
        let mut changes = Vec::with_capacity(raw.change.len());
        let mut previous_k = 0;
        for (index, entry) in raw.change.into_iter().enumerate() {
            let bad = |reason: String| ScheduleError::Entry {
                origin: origin.to_owned(),
                index,
                reason,
            };
            let whole = |t: f64| {
                let k = (t / dt_s).round();
                (t.is_finite() && t >= 0.0 && (t - k * dt_s).abs() <= 1e-9 * t.max(1.0))
                    .then_some(k as u64)
            };
            let at_k = whole(entry.at_s).ok_or_else(|| {
                bad(format!(
                    "at_s = {} s must be a finite time >= 0, a whole number of control periods \
                     ({dt_s} s)",
                    entry.at_s
                ))
            })?;
            if at_k < previous_k {
                return Err(bad(format!(
                    "at_s = {} s is before the previous entry's; entries are in time order",
                    entry.at_s
                )));
            }
            previous_k = at_k;
            if entry.set.is_empty() {
                return Err(bad("`set` changes nothing".to_owned()));
            }
            let switch = match entry.switch_at_s {
                None => SwitchTime::NextPeriodBoundary,
                Some(t) if t >= entry.at_s && whole(t).is_some() => SwitchTime::At(t),
                Some(t) => {
                    return Err(bad(format!(
                        "switch_at_s = {t} s must be a whole number of control periods, not \
                         before at_s"
                    )))
                }
            };
            let edits = entry
                .set
                .into_iter()
                .map(|(key, value)| ChangeEdit {
                    edit: ConfigEdit { key, value },
                    switch,
                })
                .collect();
            changes.push(ScheduledChange {
                index,
                at_s: entry.at_s,
                at_k,
                request: ChangeRequest {
                    source: ChangeSource::ChangesFile,
                    edits,
                },
            });
        }
        Ok(Self { changes })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_schedule_parses_into_requests_in_time_order() {
        let s = ChangeSchedule::parse(
            r#"
[[change]]
at_s = 20.0
set = { "controller.k" = [3.5, 3.5], "controller.beta" = 0.6 }
[[change]]
at_s = 30.0
switch_at_s = 32.0
set = { "trajectory.joint[1].segment" = [{ start_s = 0.0, period_s = 4.0, shape = "paper-q3" }] }
"#,
            "c.toml",
            1e-3,
        )
        .unwrap();
        assert_eq!(s.changes.len(), 2);
        assert_eq!(s.changes[0].at_k, 20_000);
        assert_eq!(s.changes[0].request.edits.len(), 2);
        assert_eq!(s.changes[1].request.edits[0].switch, SwitchTime::At(32.0));
        assert_eq!(s.changes[0].request.source, ChangeSource::ChangesFile);
    }

    #[test]
    fn a_bad_entry_is_named() {
        let err = |text: &str| {
            ChangeSchedule::parse(text, "c.toml", 1e-3)
                .unwrap_err()
                .to_string()
        };
        assert_eq!(
            err("[[change]]\nat_s = 1.0\nset = {}\n"),
            "c.toml: change[0]: `set` changes nothing"
        );
        assert!(err(
            "[[change]]\nat_s = 2.0\nset = { a = 1 }\n[[change]]\nat_s = 1.0\nset = { a = 1 }\n"
        )
        .starts_with("c.toml: change[1]: at_s = 1 s is before"));
        assert!(err("[[change]]\nat_s = 1.0005\nset = { a = 1 }\n").contains("change[0]: at_s"));
        assert!(err("[[change]]\nat = 1.0\nset = { a = 1 }\n").contains("unknown field"));
    }
}
