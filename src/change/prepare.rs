//! Validating a change request and building it, off the loop thread, into a [`PreparedChange`]
//! whose every buffer is allocated, so that applying it in the cycle only swaps.
//!
//! A [`ChangeBuilder`] keeps the run's current parameters (the resolved config with every
//! applied change, the law's configuration, the trajectory): a request is validated as edits of
//! that config ([`Config::with_edits`]: types, ranges, bounds, condition (26) unless the config
//! allows unproven gains), refused whole on the first error, and prepared against the current
//! values. One change is prepared at a time: [`ChangeBuilder::commit`] with the loop's
//! [`ChangeAck`] makes it the current state (a trajectory switch's time is known only then).

use thiserror::Error;

use super::request::{
    classify, parse_value, ChangeEdit, ChangeRequest, ChangeSource, Refusal, Target,
    CHANGEABLE_KEYS,
};
use crate::config::{AdaptationGain, Config, ConfigEdit, ConfigEditError};
use crate::contract::MAX_DOF;
use crate::control::{normalized_adaptation_gains, LawConfig};
use crate::experiment::Experiment;
use crate::node::SafetyMonitors;
use crate::summary::WindowSpare;
use crate::trajectory::{
    switched_segments, SegmentSpec, SwitchTime, Trajectory, TrajectoryError, TrajectorySwitch,
};

/// The origin named in the errors of a refused request.
pub const CHANGE_ORIGIN: &str = "change request";

/// Why a change request was refused (the run is untouched).
#[derive(Debug, Error)]
pub enum ChangeError {
    /// The request has no edits.
    #[error("the request changes nothing")]
    Empty,
    /// A key appears twice.
    #[error("{key}: given twice in one request")]
    Duplicate {
        /// The key.
        key: String,
    },
    /// A key that is fixed for a run.
    #[error("{key}: cannot change while the loop runs: {reason}")]
    Fixed {
        /// The key.
        key: String,
        /// Why.
        reason: &'static str,
    },
    /// A key that is not one that changes at run time.
    #[error("{key}: unknown key; the keys that change at run time are {CHANGEABLE_KEYS}")]
    Unknown {
        /// The key.
        key: String,
    },
    /// The edited config is not valid (the message names the key and the reason).
    #[error(transparent)]
    Invalid(#[from] ConfigEditError),
    /// A joint's new period is longer than its learning memory.
    #[error(
        "{key}: a period of {needed} samples does not fit joint {joint}'s learning memory of \
         {capacity} samples (sized for the longest period the run started with; a longer one \
         needs a new run)"
    )]
    MemoryCapacity {
        /// The key.
        key: String,
        /// Joint index.
        joint: usize,
        /// Samples the longest new period needs.
        needed: usize,
        /// Samples preallocated.
        capacity: usize,
    },
    /// A stated switch time that is not a time of the run.
    #[error(
        "{key}: switch time {at_s} s must be a finite time >= 0, a whole number of control \
         periods"
    )]
    SwitchTime {
        /// The key.
        key: String,
        /// The time given [s].
        at_s: f64,
    },
    /// The new segments do not form a trajectory (cannot happen after the config validation).
    #[error("{key}: {source}")]
    Trajectory {
        /// The key.
        key: String,
        /// What is wrong.
        source: TrajectoryError,
    },
    /// A recorded change whose values cannot be read back.
    #[error(transparent)]
    Recorded(#[from] ChangeReplayError),
    /// Another change is still on its way to the loop.
    #[error("change {id} is still being applied; send the next one after it")]
    Busy {
        /// The pending change.
        id: u64,
    },
    /// A stated switch time too close to (or before) the run's current time: it could pass
    /// before the change reaches the loop.
    #[error(
        "{key}: switch time {at_s} s is before {earliest_s} s, the run's current time plus \
         {margin_s} s for the change to reach the loop"
    )]
    SwitchTooSoon {
        /// The key.
        key: String,
        /// The time given [s].
        at_s: f64,
        /// The earliest time accepted now [s].
        earliest_s: f64,
        /// The margin [s] ([`SWITCH_MARGIN_S`]).
        margin_s: f64,
    },
    /// The switch would make a joint's desired position jump.
    #[error(
        "{key}: the desired position of joint {joint} would jump by {jump_rad:+.6} rad at the \
         switch ({at_s} s), more than safety.start_tolerance_rad = {tolerance_rad} rad; switch \
         where the new segment starts at the old one's position (e.g. at the next period \
         boundary), or set safety.allow_trajectory_jump = true"
    )]
    Jump {
        /// The key.
        key: String,
        /// Joint index.
        joint: usize,
        /// New minus old `q_d` at the switch [rad].
        jump_rad: f64,
        /// The switch time the check assumed [s].
        at_s: f64,
        /// `safety.start_tolerance_rad` [rad].
        tolerance_rad: f64,
    },
}

/// How far ahead of the run's current time a stated switch time must lie [s]: the change is
/// prepared, handed to the loop and taken at a cycle boundary; 100 ms covers that on a loaded
/// machine. A change that still arrives late switches at the joint's next period boundary.
pub const SWITCH_MARGIN_S: f64 = 0.1;

/// One key of an applied change, as the log records it.
#[derive(Debug, Clone, PartialEq)]
pub struct ChangeEntry {
    /// The config key.
    pub key: String,
    /// The value before, as TOML text (for a trajectory key: the joint's whole segment list).
    pub old: String,
    /// The value requested, as TOML text (for a trajectory key: the new segments, the first at
    /// 0 s, relative to the switch).
    pub new: String,
    /// For a trajectory key: the joint.
    pub joint: Option<usize>,
    /// For a trajectory key, once applied: the switch's trajectory time [s] (the time it took
    /// effect: a stated time that had passed when the change was applied becomes the joint's
    /// next period boundary).
    pub switch_at_s: Option<f64>,
    /// For a trajectory key, once applied: the desired-position jump at the switch, new minus
    /// old `q_d` at the switch instant [rad] (not in the log's record; `None` when read back).
    pub jump_rad: Option<f64>,
}

/// An applied change as the log records it and `halc replay` re-applies it.
#[derive(Debug, Clone, PartialEq)]
pub struct AppliedChange {
    /// The change's id in its run.
    pub id: u64,
    /// Where it came from.
    pub source: ChangeSource,
    /// Where the loop applied it.
    pub applied: AppliedAt,
    /// Its keys.
    pub entries: Vec<ChangeEntry>,
}

impl AppliedChange {
    /// The request that applies this change again (the same keys and values, every trajectory
    /// switch at its recorded time), for a replay.
    pub fn replay_request(&self) -> Result<ChangeRequest, ChangeReplayError> {
        let edits = self
            .entries
            .iter()
            .map(|e| {
                let value = parse_value(&e.new).map_err(|message| ChangeReplayError {
                    id: self.id,
                    key: e.key.clone(),
                    message,
                })?;
                Ok(ChangeEdit {
                    edit: ConfigEdit {
                        key: e.key.clone(),
                        value,
                    },
                    switch: e
                        .switch_at_s
                        .map_or(SwitchTime::NextPeriodBoundary, SwitchTime::At),
                })
            })
            .collect::<Result<_, ChangeReplayError>>()?;
        Ok(ChangeRequest {
            source: self.source,
            edits,
        })
    }
}

/// A recorded change whose value cannot be read back.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("recorded change {id}: {key}: the value is not TOML: {message}")]
pub struct ChangeReplayError {
    /// The change.
    pub id: u64,
    /// The key.
    pub key: String,
    /// The parser's message.
    pub message: String,
}

/// Where and when the loop applied a change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AppliedAt {
    /// The loop cycle it was applied before.
    pub cycle: u64,
    /// The trajectory time of that cycle [s].
    pub t_s: f64,
}

/// New state limits: the cycle's position and velocity bounds and the monitors' limits.
#[derive(Debug, Clone)]
pub(crate) struct StateLimits {
    pub(crate) q_min: Vec<f64>,
    pub(crate) q_max: Vec<f64>,
    pub(crate) qd_limit: Vec<f64>,
    pub(crate) monitors: SafetyMonitors,
}

/// An accepted change, every buffer allocated; [`crate::node::ControlCycle::apply_change`]
/// swaps it in (after which it holds the old values, to be dropped off the loop thread).
#[derive(Debug)]
pub struct PreparedChange {
    pub(crate) id: u64,
    pub(crate) source: ChangeSource,
    pub(crate) law: Option<LawConfig>,
    pub(crate) limits: Option<StateLimits>,
    pub(crate) switch: Option<TrajectorySwitch>,
    pub(crate) windows: Option<WindowSpare>,
    pub(crate) entries: Vec<ChangeEntry>,
    pub(crate) applied: Option<AppliedAt>,
}

impl PreparedChange {
    /// The change's id (1, 2, ... in a run).
    pub fn id(&self) -> u64 {
        self.id
    }

    /// Where it came from.
    pub fn source(&self) -> ChangeSource {
        self.source
    }

    /// Its keys (with the switch times once applied).
    pub fn entries(&self) -> &[ChangeEntry] {
        &self.entries
    }

    /// Where the loop applied it, once it has.
    pub fn applied(&self) -> Option<AppliedAt> {
        self.applied
    }

    /// What the log records of it, once applied (allocates: off the loop thread).
    pub fn applied_change(&self) -> Option<AppliedChange> {
        Some(AppliedChange {
            id: self.id,
            source: self.source,
            applied: self.applied?,
            entries: self.entries.clone(),
        })
    }

    /// Takes the change as applied before trajectory cycle `k_track` without a loop (its switches
    /// anchored as [`crate::node::ControlCycle::apply_change`] anchors them), for checking a
    /// schedule before a run.
    pub fn rehearse(&mut self, k_track: u64, tracking: bool, dt_s: f64) -> ChangeAck {
        if let Some(switch) = self.switch.as_mut() {
            switch.anchor(k_track, tracking);
        }
        self.applied = Some(AppliedAt {
            cycle: k_track,
            t_s: k_track as f64 * dt_s,
        });
        self.ack().expect("the change was just applied")
    }

    /// The loop's acknowledgement, once applied (a `Copy` summary for the requester).
    pub fn ack(&self) -> Option<ChangeAck> {
        let applied = self.applied?;
        let mut switch_k = [NO_SWITCH; MAX_DOF];
        let mut jump_rad = [0.0; MAX_DOF];
        if let Some(switch) = &self.switch {
            for (joint, k) in switch.switches() {
                switch_k[joint] = k.unwrap_or(NO_SWITCH);
            }
            for (joint, jump) in switch.jumps() {
                jump_rad[joint] = jump;
            }
        }
        Some(ChangeAck {
            id: self.id,
            cycle: applied.cycle,
            t_s: applied.t_s,
            switch_k,
            jump_rad,
        })
    }
}

/// No switch for this joint in [`ChangeAck::switch_k`].
pub const NO_SWITCH: u64 = u64::MAX;

/// What the loop tells the requester about an applied change (fixed-size, `Copy`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChangeAck {
    /// The change.
    pub id: u64,
    /// The loop cycle it was applied before.
    pub cycle: u64,
    /// That cycle's trajectory time [s].
    pub t_s: f64,
    /// Per joint, the trajectory cycle of its switch ([`NO_SWITCH`]: none).
    pub switch_k: [u64; MAX_DOF],
    /// Per switched joint, new minus old desired position at the switch [rad] (0 otherwise).
    pub jump_rad: [f64; MAX_DOF],
}

/// The prepared state of the change on its way to the loop.
#[derive(Debug)]
struct Pending {
    id: u64,
    config: Config,
    law: LawConfig,
    /// The switched joints' new segments (relative to the switch).
    switched: Vec<(usize, Vec<SegmentSpec>)>,
}

/// Validates and prepares changes against the run's current parameters.
#[derive(Debug)]
pub struct ChangeBuilder {
    experiment: Experiment,
    config: Config,
    law: LawConfig,
    trajectory: Trajectory,
    next_id: u64,
    pending: Option<Pending>,
    now_s: Option<f64>,
}

impl ChangeBuilder {
    /// A builder for a run of `experiment` with no change applied yet.
    pub fn new(experiment: &Experiment) -> Self {
        Self {
            experiment: experiment.clone(),
            config: experiment.config.clone(),
            law: experiment.law_config.clone(),
            trajectory: experiment.trajectory.clone(),
            next_id: 1,
            pending: None,
            now_s: None,
        }
    }

    /// Tells the builder the run's current trajectory time [s] (or a time never behind it): a
    /// stated switch time must lie [`SWITCH_MARGIN_S`] after it, and the jump check assumes a
    /// change applied now. Unset (a log's recorded changes): no margin, applied at their times.
    pub fn set_trajectory_time(&mut self, now_s: f64) {
        self.now_s = Some(now_s);
    }

    /// The run's current config (every committed change applied).
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The run's current trajectory.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The id of the change prepared and not yet committed, if any.
    pub fn pending(&self) -> Option<u64> {
        self.pending.as_ref().map(|p| p.id)
    }

    /// Forgets the pending change (it never reached the loop).
    pub fn abandon(&mut self) {
        self.pending = None;
    }

    /// Validates `request` against the current parameters and builds it; refused whole on the
    /// first error. The change is pending until [`Self::commit`].
    pub fn prepare(&mut self, request: &ChangeRequest) -> Result<Box<PreparedChange>, ChangeError> {
        if let Some(p) = &self.pending {
            return Err(ChangeError::Busy { id: p.id });
        }
        if request.edits.is_empty() {
            return Err(ChangeError::Empty);
        }
        let dt_s = self.experiment.dt_s();
        let mut targets = Vec::with_capacity(request.edits.len());
        for (i, e) in request.edits.iter().enumerate() {
            let key = &e.edit.key;
            if request.edits[..i].iter().any(|o| o.edit.key == *key) {
                return Err(ChangeError::Duplicate { key: key.clone() });
            }
            let target = classify(key).map_err(|refusal| match refusal {
                Refusal::Fixed(reason) => ChangeError::Fixed {
                    key: key.clone(),
                    reason,
                },
                Refusal::Unknown => ChangeError::Unknown { key: key.clone() },
            })?;
            if let (Target::Trajectory { .. }, SwitchTime::At(at_s)) = (target, e.switch) {
                let whole = (at_s / dt_s).round() * dt_s;
                if !(at_s.is_finite()
                    && at_s >= 0.0
                    && (at_s - whole).abs() <= 1e-9 * at_s.max(1.0))
                {
                    return Err(ChangeError::SwitchTime {
                        key: key.clone(),
                        at_s,
                    });
                }
                if let Some(now_s) = self.now_s.filter(|&now| at_s < now + SWITCH_MARGIN_S) {
                    return Err(ChangeError::SwitchTooSoon {
                        key: key.clone(),
                        at_s,
                        earliest_s: now_s + SWITCH_MARGIN_S,
                        margin_s: SWITCH_MARGIN_S,
                    });
                }
            }
            targets.push(target);
        }
        let edits: Vec<ConfigEdit> = request.edits.iter().map(|e| e.edit.clone()).collect();
        let config = self.config.with_edits(&edits, CHANGE_ORIGIN)?;

        let mut law = self.law.clone();
        let law_changed = targets.contains(&Target::Law);
        if law_changed {
            let c = &config.controller;
            law.alpha.as_mut_slice().copy_from_slice(&c.alpha);
            law.k.as_mut_slice().copy_from_slice(&c.k);
            law.k_l.as_mut_slice().copy_from_slice(&c.k_l);
            law.beta = c.beta;
            law.torque_limit_nm
                .as_mut_slice()
                .copy_from_slice(&c.torque_limit_nm);
            law.error_limit_rad
                .as_mut_slice()
                .copy_from_slice(&c.error_limit_rad);
            if c.k_a != self.config.controller.k_a {
                let k_a = match &c.k_a {
                    AdaptationGain::PerParameter(k_a) => k_a.clone(),
                    AdaptationGain::Normalized { rate } => normalized_adaptation_gains(
                        &self.experiment.controller_model(),
                        &self.trajectory,
                        dt_s,
                        *rate,
                    ),
                };
                law.k_a.as_mut_slice().copy_from_slice(&k_a);
            }
        }

        let limits = targets.contains(&Target::Safety).then(|| {
            let s = &config.safety;
            StateLimits {
                q_min: s.q_min_rad.clone(),
                q_max: s.q_max_rad.clone(),
                qd_limit: s.qd_limit_rad_s.clone(),
                monitors: SafetyMonitors::new(s, config.dof(), dt_s),
            }
        });

        let mut switches = Vec::new();
        for (e, target) in request.edits.iter().zip(&targets) {
            if let Target::Trajectory { joint } = *target {
                switches.push((
                    joint,
                    config.trajectory.joints[joint].segments.clone(),
                    e.switch,
                ));
            }
        }
        let (switch, windows) = if switches.is_empty() {
            (None, None)
        } else {
            let (switch, windows) = self.prepare_switch(&request.edits, &targets, &switches)?;
            (Some(switch), Some(windows))
        };

        let mut entries = Vec::with_capacity(edits.len());
        for (edit, target) in edits.iter().zip(&targets) {
            let old = self
                .config
                .value_at(&edit.key)
                .map_or_else(|| "(not set)".to_owned(), |v| v.to_string());
            entries.push(ChangeEntry {
                key: edit.key.clone(),
                old,
                new: edit.value.to_string(),
                joint: match target {
                    Target::Trajectory { joint } => Some(*joint),
                    _ => None,
                },
                switch_at_s: None,
                jump_rad: None,
            });
        }

        let id = self.next_id;
        self.next_id += 1;
        self.pending = Some(Pending {
            id,
            config,
            law: law.clone(),
            switched: switches.into_iter().map(|(j, segs, _)| (j, segs)).collect(),
        });
        Ok(Box::new(PreparedChange {
            id,
            source: request.source,
            law: law_changed.then_some(law),
            limits,
            switch,
            windows,
            entries,
            applied: None,
        }))
    }

    fn prepare_switch(
        &self,
        edits: &[ChangeEdit],
        targets: &[Target],
        switches: &[(usize, Vec<SegmentSpec>, SwitchTime)],
    ) -> Result<(TrajectorySwitch, WindowSpare), ChangeError> {
        let key_of = |joint: usize| {
            edits
                .iter()
                .zip(targets)
                .find(|(_, t)| **t == Target::Trajectory { joint })
                .map_or_else(String::new, |(e, _)| e.edit.key.clone())
        };
        let switch =
            self.trajectory
                .prepare_switch(switches)
                .map_err(|source| ChangeError::Trajectory {
                    key: switches.first().map_or_else(String::new, |s| key_of(s.0)),
                    source,
                })?;
        let dt_s = self.experiment.dt_s();
        let duration_s = self.config.run.duration_s;
        let mut windows = Vec::with_capacity(switches.len());
        for (joint, segments, _) in switches {
            let joint = *joint;
            let alone =
                Trajectory::new(std::slice::from_ref(segments), dt_s).map_err(|source| {
                    ChangeError::Trajectory {
                        key: key_of(joint),
                        source,
                    }
                })?;
            if self.law.kind.uses_learning() {
                let needed = alone.max_period_samples(0);
                let capacity = self.law.memory_capacity[joint];
                if needed > capacity {
                    return Err(ChangeError::MemoryCapacity {
                        key: key_of(joint),
                        joint,
                        needed,
                        capacity,
                    });
                }
            }
            // Room for the windows the joint finishes after the switch: the old ones up to it (a
            // stated time may lie ahead), one cut, then the new segments' over at most the whole
            // run. Counted here, off the loop thread.
            let capacity = self.trajectory.period_windows(joint, duration_s).len()
                + alone.period_windows(0, duration_s).len()
                + 2;
            windows.push((joint, capacity));
        }
        // The jump if the change were applied now (at a period boundary of a periodic segment
        // the old position is the same at every boundary, so a later application agrees).
        let safety = &self.config.safety;
        if !safety.allow_trajectory_jump {
            let k_now = self.now_s.map_or(0, |t| (t / dt_s).round().max(0.0) as u64);
            let mut probe = switch.clone();
            probe.anchor(k_now, k_now > 0);
            for ((joint, jump_rad), (_, k)) in probe.jumps().zip(probe.switches()) {
                if jump_rad.abs() > safety.start_tolerance_rad {
                    return Err(ChangeError::Jump {
                        key: key_of(joint),
                        joint,
                        jump_rad,
                        at_s: k.unwrap_or(0) as f64 * dt_s,
                        tolerance_rad: safety.start_tolerance_rad,
                    });
                }
            }
        }
        let spare = WindowSpare::new(switch.clone(), &windows);
        Ok((switch, spare))
    }

    /// Brings the current parameters to after the recorded `change` (validated and prepared as
    /// it was, its switches at their recorded times) without a loop: for the tools that read a
    /// log (the report's period windows follow the switched trajectory).
    pub fn apply_recorded(&mut self, change: &AppliedChange) -> Result<(), ChangeError> {
        let prepared = self.prepare(&change.replay_request()?)?;
        let dt_s = self.experiment.dt_s();
        let mut switch_k = [NO_SWITCH; MAX_DOF];
        for e in &change.entries {
            if let (Some(joint), Some(t_s)) = (e.joint, e.switch_at_s) {
                switch_k[joint] = (t_s / dt_s).round().max(0.0) as u64;
            }
        }
        self.commit(&ChangeAck {
            id: prepared.id,
            cycle: change.applied.cycle,
            t_s: change.applied.t_s,
            switch_k,
            jump_rad: [0.0; MAX_DOF],
        });
        Ok(())
    }

    /// Makes the pending change `ack.id` the current state, with its switch times. An ack of
    /// another change is ignored (returns `false`).
    pub fn commit(&mut self, ack: &ChangeAck) -> bool {
        let Some(pending) = self.pending.take_if(|p| p.id == ack.id) else {
            return false;
        };
        let Pending {
            mut config,
            law,
            switched,
            ..
        } = pending;
        let dt_s = self.experiment.dt_s();
        for (joint, new) in &switched {
            let switch_k = ack.switch_k[*joint];
            let old = &self.config.trajectory.joints[*joint].segments;
            config.trajectory.joints[*joint].segments = switched_segments(old, new, switch_k, dt_s);
        }
        if !switched.is_empty() {
            self.trajectory = Trajectory::new(&config.trajectory.segments(), dt_s)
                .expect("a switched trajectory of valid segments is valid");
        }
        self.config = config;
        self.law = law;
        true
    }
}
