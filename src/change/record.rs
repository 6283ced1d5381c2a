//! The one conversion between applied changes and the log's [`ChangeRecord`]s (one per key).

use std::collections::BTreeMap;

use super::prepare::{AppliedAt, AppliedChange, ChangeEntry, PreparedChange};
use super::request::ChangeSource;
use crate::record::{ChangeLog, ChangeRecord};

impl AppliedChange {
    /// The change's records, one per key, stamped `stamp_ns`.
    pub fn to_records(&self, stamp_ns: u64) -> Vec<ChangeRecord> {
        self.entries
            .iter()
            .map(|e| ChangeRecord {
                stamp_ns,
                cycle: self.applied.cycle,
                change_id: self.id,
                t_s: self.applied.t_s,
                switch_at_s: e.switch_at_s.unwrap_or(f64::NAN),
                source: self.source.as_str().to_owned(),
                key: e.key.clone(),
                old_value: e.old.clone(),
                new_value: e.new.clone(),
            })
            .collect()
    }

    /// The changes that `records` (a log's, in any order) describe, by id; records of an
    /// unknown source or a trajectory key's joint that cannot be read are reported.
    pub fn from_records(records: &[ChangeRecord]) -> Result<Vec<AppliedChange>, ChangeRecordError> {
        let mut by_id: BTreeMap<u64, AppliedChange> = BTreeMap::new();
        for r in records {
            let source = ChangeSource::from_name(&r.source).ok_or_else(|| ChangeRecordError {
                id: r.change_id,
                reason: format!("unknown source `{}`", r.source),
            })?;
            let joint = match super::request::classify(&r.key) {
                Ok(super::request::Target::Trajectory { joint }) => Some(joint),
                _ => None,
            };
            let change = by_id.entry(r.change_id).or_insert_with(|| AppliedChange {
                id: r.change_id,
                source,
                applied: AppliedAt {
                    cycle: r.cycle,
                    t_s: r.t_s,
                },
                entries: Vec::new(),
            });
            if change.applied.cycle != r.cycle {
                return Err(ChangeRecordError {
                    id: r.change_id,
                    reason: format!(
                        "its keys were recorded at cycles {} and {}",
                        change.applied.cycle, r.cycle
                    ),
                });
            }
            change.entries.push(ChangeEntry {
                key: r.key.clone(),
                old: r.old_value.clone(),
                new: r.new_value.clone(),
                joint,
                switch_at_s: (!r.switch_at_s.is_nan()).then_some(r.switch_at_s),
                jump_rad: None,
            });
        }
        let mut changes: Vec<AppliedChange> = by_id.into_values().collect();
        changes.sort_by_key(|c| (c.applied.cycle, c.id));
        Ok(changes)
    }
}

/// A log's change records that do not make a change.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("recorded change {id}: {reason}")]
pub struct ChangeRecordError {
    /// The change id.
    pub id: u64,
    /// What is wrong.
    pub reason: String,
}

impl ChangeLog for PreparedChange {
    fn change_records(&self, stamp_ns: u64) -> Vec<ChangeRecord> {
        self.applied_change()
            .map_or_else(Vec::new, |c| c.to_records(stamp_ns))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_applied_change_round_trips_through_its_records() {
        let change = AppliedChange {
            id: 2,
            source: ChangeSource::Ctl,
            applied: AppliedAt {
                cycle: 12_345,
                t_s: 12.3,
            },
            entries: vec![
                ChangeEntry {
                    key: "controller.k".into(),
                    old: "[3.0, 3.0]".into(),
                    new: "[3.5, 3.5]".into(),
                    joint: None,
                    switch_at_s: None,
                    jump_rad: None,
                },
                ChangeEntry {
                    key: "trajectory.joint[1].segment".into(),
                    old: "[]".into(),
                    new: "[]".into(),
                    joint: Some(1),
                    switch_at_s: Some(15.0),
                    jump_rad: None,
                },
            ],
        };
        let records = change.to_records(99);
        assert_eq!(records.len(), 2);
        assert!(records[0].switch_at_s.is_nan());
        assert_eq!(AppliedChange::from_records(&records).unwrap(), [change]);
        let mut bad = records.clone();
        bad[0].source = "telnet".into();
        assert!(AppliedChange::from_records(&bad).is_err());
    }
}
