//! Foxglove's parameter panel on the controller: the [`ParameterStore`] the daemon gives its
//! live view. The parameters are the keys that change at run time
//! ([`crate::change::current_values`]) with their current values; a `setParameters` is ONE
//! change request, source `foxglove`, through the run's [`ChangeDesk`], the same path as
//! `halc ctl set` (validated whole, refused whole, applied by the loop at a cycle boundary,
//! recorded). It runs on the live view's server thread; the loop thread never sees it.

use super::change_desk::ChangeDesk;
use crate::change::{current_values, ChangeEdit, ChangeRequest, ChangeSource};
use crate::config::ConfigEdit;
use crate::live::parameter_json::{config_value_of, parameter_of};
use crate::live::{ParameterSet, ParameterStore, ParameterValue};
use crate::trajectory::SwitchTime;

/// The controller's parameters for the live view.
pub(crate) struct LiveParameters {
    desk: ChangeDesk,
    /// [`ChangeDesk::applied`] when the clients last heard of the values.
    seen: u64,
}

impl LiveParameters {
    pub(crate) fn new(desk: ChangeDesk) -> Self {
        let seen = desk.applied();
        Self { desk, seen }
    }

    fn values(&self, names: &[String]) -> Vec<ParameterValue> {
        self.desk
            .with_config(current_values)
            .into_iter()
            .filter(|(key, _)| names.is_empty() || names.contains(key))
            .map(|(key, value)| parameter_of(&key, &value))
            .collect()
    }

    /// The request for `values`, or the first one that is no config value.
    fn request(values: &[ParameterValue]) -> Result<ChangeRequest, String> {
        let edits = values
            .iter()
            .map(|p| {
                Ok(ChangeEdit {
                    edit: ConfigEdit {
                        key: p.name.clone(),
                        value: config_value_of(p)?,
                    },
                    switch: SwitchTime::NextPeriodBoundary,
                })
            })
            .collect::<Result<_, String>>()?;
        Ok(ChangeRequest {
            source: ChangeSource::Foxglove,
            edits,
        })
    }
}

impl ParameterStore for LiveParameters {
    fn get(&mut self, names: &[String]) -> Vec<ParameterValue> {
        self.values(names)
    }

    fn set(&mut self, values: Vec<ParameterValue>) -> ParameterSet {
        let names: Vec<String> = values.iter().map(|p| p.name.clone()).collect();
        let refused = match Self::request(&values) {
            Err(why) => Some(why),
            Ok(request) => self.desk.set(&request).err().map(|e| e.to_string()),
        };
        ParameterSet {
            values: self.values(&names),
            refused,
        }
    }

    fn changed(&mut self) -> Option<Vec<ParameterValue>> {
        // Lock-free until something changed (late acks are the ctl server's to collect).
        let applied = self.desk.applied();
        if applied == self.seen {
            return None;
        }
        self.seen = applied;
        Some(self.values(&[]))
    }
}
