//! What a change request says: config keys with TOML values, where it came from, and when a
//! trajectory switch takes effect; which keys may change while the loop runs and why the others
//! may not.

use thiserror::Error;

use crate::config::{Config, ConfigEdit};
use crate::trajectory::SwitchTime;

/// Where a change came from (recorded with it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChangeSource {
    /// `halc ctl set`.
    Ctl,
    /// A `halc sim --changes` schedule.
    ChangesFile,
    /// The live view's parameter panel.
    Foxglove,
}

impl ChangeSource {
    /// Every source.
    pub const ALL: [ChangeSource; 3] = [
        ChangeSource::Ctl,
        ChangeSource::ChangesFile,
        ChangeSource::Foxglove,
    ];

    /// The name in logs (`ctl`, `changes-file`, `foxglove`).
    pub fn as_str(self) -> &'static str {
        match self {
            ChangeSource::Ctl => "ctl",
            ChangeSource::ChangesFile => "changes-file",
            ChangeSource::Foxglove => "foxglove",
        }
    }

    /// The source named `name` ([`Self::as_str`]).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.as_str() == name)
    }
}

/// One key of a request and when, for a trajectory key, the switch takes effect.
#[derive(Debug, Clone, PartialEq)]
pub struct ChangeEdit {
    /// The key and its new value.
    pub edit: ConfigEdit,
    /// For `trajectory.joint[J].segment`: when the joint switches (ignored for other keys).
    pub switch: SwitchTime,
}

/// A change request: every edit is accepted or the request is refused whole.
#[derive(Debug, Clone, PartialEq)]
pub struct ChangeRequest {
    /// Where it came from.
    pub source: ChangeSource,
    /// The keys to change, in order.
    pub edits: Vec<ChangeEdit>,
}

impl ChangeRequest {
    /// A request from `KEY=VALUE` assignments (`controller.k=[3.5, 3.5]`), trajectory switches at
    /// `switch`.
    pub fn from_assignments<S: AsRef<str>>(
        source: ChangeSource,
        assignments: &[S],
        switch: SwitchTime,
    ) -> Result<Self, ChangeParseError> {
        let edits = assignments
            .iter()
            .map(|a| {
                Ok(ChangeEdit {
                    edit: parse_assignment(a.as_ref())?,
                    switch,
                })
            })
            .collect::<Result<_, ChangeParseError>>()?;
        Ok(Self { source, edits })
    }
}

/// A `KEY=VALUE` assignment that is not one.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ChangeParseError {
    /// No `=`.
    #[error("`{text}`: not KEY=VALUE")]
    NoEquals {
        /// The assignment as given.
        text: String,
    },
    /// The value is not a TOML value.
    #[error("{key}: the value `{value}` is not a TOML value ({message}; strings need quotes)")]
    NotToml {
        /// The key.
        key: String,
        /// The value as given.
        value: String,
        /// The TOML parser's message.
        message: String,
    },
}

/// `KEY=VALUE` with a TOML value (`controller.beta=0.6`, `controller.k=[3.5, 3.5]`,
/// `trajectory.joint[1].segment=[{start_s = 0.0, period_s = 4.0, shape = "paper-q3"}]`).
pub fn parse_assignment(text: &str) -> Result<ConfigEdit, ChangeParseError> {
    let (key, value) = text
        .split_once('=')
        .ok_or_else(|| ChangeParseError::NoEquals {
            text: text.to_owned(),
        })?;
    let (key, value) = (key.trim(), value.trim());
    let value = parse_value(value).map_err(|message| ChangeParseError::NotToml {
        key: key.to_owned(),
        value: value.to_owned(),
        message,
    })?;
    Ok(ConfigEdit {
        key: key.to_owned(),
        value,
    })
}

/// One TOML value from its text (`0.6`, `[1.0, 2.0]`, `{ normalized = 0.1 }`).
pub fn parse_value(text: &str) -> Result<toml::Value, String> {
    let mut doc: toml::Table =
        toml::from_str(&format!("value = {text}")).map_err(|e| one_line(e.message()))?;
    doc.remove("value").ok_or_else(|| "no value".to_owned())
}

fn one_line(message: &str) -> String {
    message.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// What part of the running controller a key changes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Target {
    /// The law's gains and limits.
    Law,
    /// The state limits and safety monitors.
    Safety,
    /// A joint's trajectory segments.
    Trajectory {
        /// The joint (0-based).
        joint: usize,
    },
}

/// The keys that change at run time, for messages.
pub const CHANGEABLE_KEYS: &str = "controller.{alpha, k, k_l, k_a, beta, torque_limit_nm, \
     error_limit_rad}, safety.{q_limit_rad, q_min_rad, q_max_rad, qd_limit_rad_s, \
     torque_rate_limit_nm_s, saturation_limit_s, theta_norm_limit}, trajectory.joint[J].segment";

/// The keys of the law and the safety monitors that change at run time, in the order `halc ctl
/// status` and the live view's parameter panel list them (then one
/// `trajectory.joint[J].segment` per joint, see [`current_values`]).
pub const RUNTIME_KEYS: [&str; 14] = [
    "controller.alpha",
    "controller.k",
    "controller.k_l",
    "controller.k_a",
    "controller.beta",
    "controller.torque_limit_nm",
    "controller.error_limit_rad",
    "safety.q_limit_rad",
    "safety.q_min_rad",
    "safety.q_max_rad",
    "safety.qd_limit_rad_s",
    "safety.torque_rate_limit_nm_s",
    "safety.saturation_limit_s",
    "safety.theta_norm_limit",
];

/// Every key of `config` that changes at run time and is set, with its value: the
/// [`RUNTIME_KEYS`] (a position limit in the form the config uses), then each joint's
/// `trajectory.joint[J].segment`.
pub fn current_values(config: &Config) -> Vec<(String, toml::Value)> {
    let Some(doc) = config
        .to_toml_string()
        .ok()
        .and_then(|t| toml::from_str::<toml::Table>(&t).ok())
    else {
        return Vec::new();
    };
    let doc = toml::Value::Table(doc);
    let mut keys: Vec<String> = RUNTIME_KEYS.iter().map(|k| (*k).to_owned()).collect();
    keys.extend((0..config.dof()).map(|j| format!("trajectory.joint[{j}].segment")));
    keys.into_iter()
        .filter_map(|key| {
            let value = Config::value_in(&doc, &key)?;
            Some((key, value))
        })
        .collect()
}

/// Why a key cannot change at run time.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Refusal {
    /// A key of the config that is fixed for a run, and why.
    Fixed(&'static str),
    /// Not a key this classification knows.
    Unknown,
}

/// What `key` changes, or why it cannot change at run time.
pub(crate) fn classify(key: &str) -> Result<Target, Refusal> {
    let (table, rest) = key.split_once('.').unwrap_or((key, ""));
    match (table, rest) {
        (
            "controller",
            "alpha" | "k" | "k_l" | "k_a" | "beta" | "torque_limit_nm" | "error_limit_rad",
        ) => Ok(Target::Law),
        ("controller", "kind") => Err(Refusal::Fixed(
            "the controller kind decides which state the law keeps; it is fixed for a run",
        )),
        ("controller", "learning_filter") => Err(Refusal::Fixed(
            "the learning filter is fixed for a run (its memory was filtered with it)",
        )),
        ("controller", "allow_unproven_gains") => Err(Refusal::Fixed(
            "a policy of the config file: a running controller cannot waive condition (26) for \
             itself",
        )),
        ("controller", "theta_hat0") => Err(Refusal::Fixed(
            "only the initial estimate; the running estimate is the law's state",
        )),
        (
            "safety",
            "q_limit_rad"
            | "q_min_rad"
            | "q_max_rad"
            | "qd_limit_rad_s"
            | "torque_rate_limit_nm_s"
            | "saturation_limit_s"
            | "theta_norm_limit",
        ) => Ok(Target::Safety),
        ("safety", "startup" | "start_tolerance_rad" | "move_time_s") => {
            Err(Refusal::Fixed("used only at start-up, which is over"))
        }
        ("trajectory", rest) => {
            let joint = rest
                .strip_prefix("joint[")
                .and_then(|r| r.split_once(']'))
                .and_then(|(i, tail)| Some((i.parse::<usize>().ok()?, tail)));
            match joint {
                Some((joint, ".segment")) => Ok(Target::Trajectory { joint }),
                Some((_, ".name")) => Err(Refusal::Fixed(
                    "joint names are checked against the drive's when the run starts",
                )),
                _ => Err(Refusal::Unknown),
            }
        }
        ("robot", _) => Err(Refusal::Fixed(
            "the arm model, its joints and parameters are fixed for a run",
        )),
        ("loop", _) => Err(Refusal::Fixed(
            "the loop's period and timing are fixed when it starts",
        )),
        ("rt", _) => Err(Refusal::Fixed(
            "the loop thread's real-time set-up is made once, at start",
        )),
        ("run", _) => Err(Refusal::Fixed(
            "the run length is fixed when the loop starts",
        )),
        ("plant", _) => Err(Refusal::Fixed(
            "the drive's settings belong to the drive process",
        )),
        ("record", _) => Err(Refusal::Fixed(
            "the recording is set up when the run starts",
        )),
        _ => Err(Refusal::Unknown),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn assignments_parse_keys_and_toml_values() {
        let e = parse_assignment(" controller.k = [3.5, 3.5] ").unwrap();
        assert_eq!(e.key, "controller.k");
        assert_eq!(e.value.to_string(), "[3.5, 3.5]");
        let e = parse_assignment(
            r#"trajectory.joint[1].segment=[{start_s = 0.0, period_s = 4.0, shape = "paper-q3"}]"#,
        )
        .unwrap();
        assert_eq!(e.key, "trajectory.joint[1].segment");
        assert!(e.value.as_array().is_some());
        assert!(matches!(
            parse_assignment("controller.k"),
            Err(ChangeParseError::NoEquals { .. })
        ));
        let err = parse_assignment("controller.kind=hybrid")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("controller.kind: the value `hybrid` is not a TOML value"),
            "{err}"
        );
    }

    #[test]
    fn keys_are_classified_or_refused_with_a_reason() {
        assert_eq!(classify("controller.beta"), Ok(Target::Law));
        assert_eq!(classify("safety.qd_limit_rad_s"), Ok(Target::Safety));
        assert_eq!(
            classify("trajectory.joint[1].segment"),
            Ok(Target::Trajectory { joint: 1 })
        );
        for fixed in [
            "robot.model",
            "loop.rate_hz",
            "controller.kind",
            "plant.substeps",
        ] {
            assert!(matches!(classify(fixed), Err(Refusal::Fixed(_))), "{fixed}");
        }
        for unknown in ["controller.gain", "nosuch", "trajectory.joint[x].segment"] {
            assert_eq!(classify(unknown), Err(Refusal::Unknown), "{unknown}");
        }
    }

    #[test]
    fn sources_round_trip_through_their_names() {
        for s in ChangeSource::ALL {
            assert_eq!(ChangeSource::from_name(s.as_str()), Some(s));
        }
    }
}
