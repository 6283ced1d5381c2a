//! Edits of a resolved config by dotted key (`controller.k`, `trajectory.joint[1].segment`),
//! validated whole like a file: the resolved config is written as TOML, the edited values are
//! put at their keys, and the text goes through the same parse and validation as a config file
//! ([`Config::from_stored_toml`], its URDF files from the copies already read). What a file
//! could not say, an edit cannot either; errors name the origin and the key.

use thiserror::Error;

use super::{Config, ConfigError, UrdfSource};

/// One edit: the value (any TOML value) to put at a dotted key path with 0-based indices.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigEdit {
    /// The key path, e.g. `controller.k` or `trajectory.joint[1].segment`.
    pub key: String,
    /// The new value.
    pub value: toml::Value,
}

/// Why edits could not make a valid config.
#[derive(Debug, Error)]
pub enum ConfigEditError {
    /// The key path is not one a config has (an unknown table, an index out of range).
    #[error("{origin}: {key}: {reason}")]
    BadKey {
        /// Named in the message (the request's source).
        origin: String,
        /// The key as given.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The edited config is not valid (types, ranges, bounds, condition (26), ...).
    #[error(transparent)]
    Invalid(#[from] ConfigError),
    /// The resolved config could not be written as TOML (cannot happen for a validated config).
    #[error("the resolved config cannot be written as TOML: {0}")]
    Serialize(#[from] toml::ser::Error),
    /// The resolved config's TOML could not be read back (cannot happen for a validated config).
    #[error("the resolved config's TOML cannot be read back: {0}")]
    Reparse(#[from] toml::de::Error),
}

/// One step of a key path: a table key, optionally indexed into an array (`joint[1]`).
struct Step<'a> {
    name: &'a str,
    index: Option<usize>,
}

fn parse_path(key: &str) -> Option<Vec<Step<'_>>> {
    key.split('.')
        .map(|part| {
            let (name, index) = match part.split_once('[') {
                Some((name, rest)) => {
                    let index = rest.strip_suffix(']')?.parse().ok()?;
                    (name, Some(index))
                }
                None => (part, None),
            };
            let ok = !name.is_empty()
                && name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
            ok.then_some(Step { name, index })
        })
        .collect()
}

impl Config {
    /// This config with `edits` applied (in order), validated whole; `origin` is named in
    /// errors (e.g. `change request`).
    pub fn with_edits(
        &self,
        edits: &[ConfigEdit],
        origin: &str,
    ) -> Result<Config, ConfigEditError> {
        let mut doc: toml::Table = toml::from_str(&self.to_toml_string()?)?;
        for edit in edits {
            let bad = |reason: &str| ConfigEditError::BadKey {
                origin: origin.to_owned(),
                key: edit.key.clone(),
                reason: reason.to_owned(),
            };
            let steps = parse_path(&edit.key).ok_or_else(|| {
                bad("not a key path (dotted names with 0-based indices, e.g. trajectory.joint[1].segment)")
            })?;
            let (last, parents) = steps.split_last().ok_or_else(|| bad("empty key"))?;
            let mut table = &mut doc;
            for step in parents {
                let entry = table
                    .get_mut(step.name)
                    .ok_or_else(|| bad(&format!("no table `{}` in the config", step.name)))?;
                let entry = match step.index {
                    None => entry,
                    Some(i) => entry
                        .as_array_mut()
                        .ok_or_else(|| bad(&format!("`{}` is not an array", step.name)))?
                        .get_mut(i)
                        .ok_or_else(|| bad(&format!("`{}` has no entry [{i}]", step.name)))?,
                };
                table = entry
                    .as_table_mut()
                    .ok_or_else(|| bad(&format!("`{}` is not a table", step.name)))?;
            }
            if last.index.is_some() {
                return Err(bad(
                    "the last part of the key names a whole value, not an entry",
                ));
            }
            position_limit_form(table, last.name);
            // A key the schema does not have is refused by the validation below, naming it.
            table.insert(last.name.to_owned(), edit.value.clone());
        }
        let text = toml::to_string(&doc)?;
        Config::from_stored_toml(&text, origin, UrdfSource::of(self.urdf_files()))
            .map_err(|e| ConfigEditError::Invalid(e.without_line()))
    }
}

impl Config {
    /// The value at a dotted key path in the resolved config (as [`Config::to_toml_string`]
    /// writes it), if it has one: the old value of an edit.
    pub fn value_at(&self, key: &str) -> Option<toml::Value> {
        let doc: toml::Table = toml::from_str(&self.to_toml_string().ok()?).ok()?;
        Self::value_in(&toml::Value::Table(doc), key)
    }

    /// The value at `key` in `doc`, a resolved config as a TOML document (for reading many
    /// keys of one config: [`Self::value_at`] serializes it for each).
    pub fn value_in(doc: &toml::Value, key: &str) -> Option<toml::Value> {
        let mut value = doc;
        for step in parse_path(key)? {
            value = value.as_table()?.get(step.name)?;
            if let Some(i) = step.index {
                value = value.as_array()?.get(i)?;
            }
        }
        Some(value.clone())
    }
}

/// The resolved `[safety]` spells the position limits in one of two forms, `q_limit_rad` or
/// `q_min_rad` with `q_max_rad`; an edit of one form replaces the other.
fn position_limit_form(table: &mut toml::Table, key: &str) {
    match key {
        "q_limit_rad" => {
            table.remove("q_min_rad");
            table.remove("q_max_rad");
        }
        "q_min_rad" | "q_max_rad" => {
            if let Some(toml::Value::Array(limits)) = table.remove("q_limit_rad") {
                let neg: Vec<toml::Value> = limits
                    .iter()
                    .map(|v| toml::Value::Float(-v.as_float().unwrap_or(f64::NAN)))
                    .collect();
                table.insert("q_min_rad".to_owned(), toml::Value::Array(neg));
                table.insert("q_max_rad".to_owned(), toml::Value::Array(limits));
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn edit(key: &str, value: &str) -> ConfigEdit {
        let doc: toml::Table = toml::from_str(&format!("v = {value}")).unwrap();
        ConfigEdit {
            key: key.to_owned(),
            value: doc["v"].clone(),
        }
    }

    fn edited(edits: &[ConfigEdit]) -> Result<Config, ConfigEditError> {
        Config::paper_default().with_edits(edits, "change request")
    }

    #[test]
    fn an_edit_changes_exactly_its_key() {
        let c = edited(&[
            edit("controller.k", "[3.5, 3.5]"),
            edit("controller.beta", "0.6"),
        ])
        .unwrap();
        let mut expected = Config::paper_default();
        expected.controller.k = vec![3.5, 3.5];
        expected.controller.beta = 0.6;
        assert_eq!(c, expected);
    }

    #[test]
    fn an_edit_is_validated_like_a_file() {
        let err = edited(&[edit("controller.beta", "1.5")]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "change request: controller.beta: must be in (0, 1), got 1.5"
        );
        let err = edited(&[edit("controller.k_l", "[2.9, 3.2]")])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("controller.k_l[1]") && err.contains("(26)"),
            "{err}"
        );
        let err = edited(&[edit("controller.k", "\"fast\"")])
            .unwrap_err()
            .to_string();
        // No line number: the edited text is halc's own, not the user's.
        assert!(
            err.starts_with("change request: controller.k: wrong type"),
            "{err}"
        );
        let err = edited(&[edit("controller.gain", "1.0")])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("controller.gain") && err.contains("unknown key"),
            "{err}"
        );
        let err = edited(&[edit("nosuch.k", "1.0")]).unwrap_err().to_string();
        assert!(
            err.contains("nosuch.k") && err.contains("no table"),
            "{err}"
        );
        let err = edited(&[edit("trajectory.joint[5].segment", "[]")])
            .unwrap_err()
            .to_string();
        assert!(err.contains("no entry [5]"), "{err}");
    }

    #[test]
    fn a_joint_segment_list_is_replaced_whole() {
        let c = edited(&[edit(
            "trajectory.joint[1].segment",
            r#"[{ start_s = 0.0, period_s = 2.0, shape = "fourier", sin = [0.3] }]"#,
        )])
        .unwrap();
        assert_eq!(c.trajectory.joints[1].segments.len(), 1);
        assert_eq!(c.trajectory.joints[1].segments[0].period_s, 2.0);
        assert_eq!(
            c.trajectory.joints[0],
            Config::paper_default().trajectory.joints[0]
        );
    }

    #[test]
    fn value_at_reads_the_resolved_value() {
        let c = Config::paper_default();
        assert_eq!(c.value_at("controller.beta").unwrap().to_string(), "0.5");
        assert_eq!(
            c.value_at("controller.k").unwrap().to_string(),
            "[3.0, 3.0]"
        );
        let segs = c
            .value_at("trajectory.joint[1].segment")
            .unwrap()
            .to_string();
        assert!(segs.contains("paper-q3") && segs.starts_with('['), "{segs}");
        assert!(c.value_at("controller.nosuch").is_none());
    }

    #[test]
    fn a_one_sided_position_limit_replaces_the_symmetric_form() {
        let c = edited(&[edit("safety.q_min_rad", "[-1.0, -2.0]")]).unwrap();
        assert_eq!(c.safety.q_min_rad, [-1.0, -2.0]);
        assert_eq!(c.safety.q_max_rad, [3.5, 3.5]);
    }
}
