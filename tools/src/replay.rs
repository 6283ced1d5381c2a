//! `halc replay`: feeds a controller log's recorded joint states back through the same control
//! cycle the daemon ran, and compares what it computes with what was recorded, bit for bit.
//!
//! The recorded stale and skipped-slot flags are replayed too, since they advance the learning
//! memory, and so are the recorded parameter changes (`/controller/changes`): each is validated
//! and prepared again and applied before the cycle it was applied before, through the same
//! [`ControlCycle::apply_change`], so a run with changes replays bit for bit. With another config (`--config`), the same states go through other gains or another
//! controller: a what-if on recorded data, not a new experiment, because the plant is not
//! re-simulated (the recorded states stay the ones the original torques produced).

use std::path::{Path, PathBuf};

use halc::change::{AppliedChange, ChangeBuilder};
use halc::config::Config;
use halc::contract::{JointState, MAX_DOF};
use halc::experiment::ExperimentError;
use halc::node::{ControlCycle, CycleStop};
use halc::record::{
    cycle_flags, first_difference, ControllerCycleRecord, FieldDifference, RecordReadError,
    RecordWriteError, RecordWriter, RecorderOptions, Role, RunMetadata,
};
use halc::record::{LogConfigError, LogReader};
use halc::summary::SummaryBuilder;
use serde::Serialize;
use thiserror::Error;

/// Flags set by the loop (timing), as opposed to the control cycle; replay copies them.
const LOOP_FLAGS: u32 = cycle_flags::LATE | cycle_flags::DEADLINE_MISS | cycle_flags::SKIPPED;

/// Why a log cannot be replayed.
#[derive(Debug, Error)]
pub enum ReplayError {
    /// The file could not be read as a halc log.
    #[error("{0}")]
    Read(#[from] RecordReadError),
    /// The log is a plant log (or another role).
    #[error("{path}: a {role} log; replay needs a controller log")]
    NotAControllerLog {
        /// The file.
        path: PathBuf,
        /// Its role.
        role: String,
    },
    /// The log holds no cycle to compare (a run refused at start-up, a log cut after its
    /// header): nothing was checked, which is not a success.
    #[error("{path}: {what}; nothing to replay")]
    NoCycles {
        /// The file.
        path: PathBuf,
        /// What the log lacks.
        what: &'static str,
    },
    /// `--plant` was given a log that is not a plant log.
    #[error("{path}: not a plant log; `replay --plant` needs the plant's log")]
    NotAPlantLog {
        /// The file.
        path: PathBuf,
    },
    /// The log's config, or the experiment for its arrays, cannot be had.
    #[error("{0}")]
    LogConfig(#[from] LogConfigError),
    /// The config could not build an experiment.
    #[error("{0}")]
    Experiment(#[from] ExperimentError),
    /// The what-if output could not be written.
    #[error("{0}")]
    Write(#[from] RecordWriteError),
    /// A recorded change cannot be applied again (unreadable, or refused by the config).
    #[error("{path}: recorded change {id}: {message}")]
    Change {
        /// The file.
        path: PathBuf,
        /// The change's id.
        id: u64,
        /// Why.
        message: String,
    },
}

/// The first cycle whose recomputation differs from the log.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplayMismatch {
    /// Cycle index.
    pub cycle: u64,
    /// `topic.field[index]` of the first differing value.
    pub field: String,
    /// The recorded value, read as a float.
    pub recorded: f64,
    /// The replayed value, read as a float.
    pub replayed: f64,
    /// The recorded value's bits (integers and flags are compared as bits too).
    pub recorded_bits: u64,
    /// The replayed value's bits.
    pub replayed_bits: u64,
    /// Cycles after this one that differ too.
    pub following_differing: u64,
}

/// The outcome of a replay.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplayReport {
    /// Cycles replayed.
    pub cycles: u64,
    /// Cycles identical to the log.
    pub identical: u64,
    /// The first mismatch, if any (only meaningful without a config override).
    pub first_mismatch: Option<ReplayMismatch>,
    /// Where the replay stopped early with a fault the recorded run did not have.
    pub fault: Option<String>,
    /// Warnings from reading the log (truncation, skipped chunks).
    pub warnings: Vec<String>,
    /// Whether another config was used (a what-if: the plant is not re-simulated).
    pub what_if: bool,
    /// Recorded parameter changes applied again.
    pub changes: u64,
    /// The what-if output log, if written.
    pub out: Option<PathBuf>,
}

impl ReplayReport {
    /// Whether every cycle was identical.
    pub fn is_identical(&self) -> bool {
        self.first_mismatch.is_none() && self.fault.is_none() && self.identical == self.cycles
    }
}

/// Options of a replay.
#[derive(Debug, Clone, Default)]
pub struct ReplayOptions {
    /// Replace the stored config (what-if).
    pub config: Option<Config>,
    /// Write the recomputed cycles to this MCAP file.
    pub out: Option<PathBuf>,
}

/// Replays the controller log at `path`.
pub fn replay_log(path: &Path, opts: &ReplayOptions) -> Result<ReplayReport, ReplayError> {
    let log = LogReader::open(path)?;
    if log.role() != Role::Controller {
        return Err(ReplayError::NotAControllerLog {
            path: path.to_path_buf(),
            role: format!("{:?}", log.role()).to_lowercase(),
        });
    }
    let layout = log.layout();
    let what_if = opts.config.is_some();
    let experiment = log.experiment(opts.config.as_ref())?;
    let mut cycle = ControlCycle::new(&experiment).map_err(ExperimentError::from)?;
    if log.cycle_count() == 0 {
        return Err(ReplayError::NoCycles {
            path: path.to_path_buf(),
            what: "the log has no complete cycle",
        });
    }
    // Streamed: one record at a time, whatever the log's length.
    let records = log.controller_cycles_iter()?;

    let mut writer = match &opts.out {
        Some(out) => {
            let mut meta = RunMetadata::of_config(
                &experiment.config,
                experiment.config.to_toml_string().unwrap_or_default(),
                layout,
            );
            meta.extra
                .insert("replay_of".into(), path.display().to_string());
            meta.extra.insert("what_if".into(), what_if.to_string());
            Some(RecordWriter::spawn::<ControllerCycleRecord>(
                out,
                RecorderOptions::default(),
                meta,
            )?)
        }
        None => None,
    };

    let mut report = ReplayReport {
        cycles: 0,
        identical: 0,
        first_mismatch: None,
        fault: None,
        warnings: log.report().warnings.clone(),
        what_if,
        changes: 0,
        out: opts.out.clone(),
    };
    let change_error = |id, message| ReplayError::Change {
        path: path.to_path_buf(),
        id,
        message,
    };
    let recorded_changes = AppliedChange::from_records(log.changes())
        .map_err(|e| change_error(e.id, e.reason.clone()))?;
    let mut recorded_changes = recorded_changes.into_iter().peekable();
    let mut change_builder = ChangeBuilder::new(&experiment);
    let mut summary = SummaryBuilder::for_trajectory(
        &experiment.trajectory,
        &experiment.joint_names(),
        experiment.config.controller.kind,
        experiment.config.run.duration_s,
    );
    let mut last_state: Option<JointState> = None;
    for recorded in records {
        let recorded = &recorded?;
        // As in the loop: the changes applied at the start of this slot, first.
        while let Some(applied) = recorded_changes.next_if(|c| c.applied.cycle <= recorded.cycle) {
            let request = applied
                .replay_request()
                .map_err(|e| change_error(applied.id, e.to_string()))?;
            let mut change = change_builder
                .prepare(&request)
                .map_err(|e| change_error(applied.id, e.to_string()))?;
            let ack = cycle.apply_change(recorded.cycle, &mut change, &mut summary);
            change_builder.commit(&ack);
            report.changes += 1;
            if let Some((rec, _)) = writer.as_mut() {
                let stamp_ns = recorded.slot_start_ns;
                if rec.push_change(stamp_ns, change, true).is_err() {
                    report.warnings.push(format!(
                        "change {} could not be written to the output",
                        applied.id
                    ));
                }
            }
        }
        if recorded.flags & cycle_flags::FAULT != 0 {
            // The cycle the run stopped at: it computed nothing to compare (the stop itself
            // is in the log's events).
            continue;
        }
        report.cycles += 1;
        cycle.skipped(u64::from(recorded.skipped_before));
        let replayed = if recorded.flags & cycle_flags::STALE != 0 {
            let state = last_state.unwrap_or_else(|| state_of(recorded));
            let mut r = cycle.stale(recorded.cycle, &state);
            // A stale record carries the state last received, like the live one.
            copy_state(&mut r, recorded);
            Ok(r)
        } else {
            let state = state_of(recorded);
            last_state = Some(state);
            cycle.step(recorded.cycle, &state).map(|out| out.record)
        };
        let mut replayed = match replayed {
            Ok(r) => r,
            Err(stop) => {
                report.fault = Some(describe_stop(recorded.cycle, &stop));
                break;
            }
        };
        copy_loop_fields(&mut replayed, recorded);
        if let Some((rec, _)) = writer.as_mut() {
            // The writer thread drains as we go; a full ring would drop, so wait for room.
            rec.push_waiting(replayed);
        }
        match first_difference(recorded, &replayed) {
            None => report.identical += 1,
            Some(diff) => match &mut report.first_mismatch {
                None => {
                    report.first_mismatch = Some(mismatch(recorded.cycle, &diff));
                }
                Some(first) => first.following_differing += 1,
            },
        }
    }
    if let Some((rec, handle)) = writer {
        drop(rec);
        handle.finish(serde_json::to_string(&report).ok())?;
    }
    if report.cycles == 0 && report.fault.is_none() {
        return Err(ReplayError::NoCycles {
            path: path.to_path_buf(),
            what: "the log's only cycles are the stop cycle, which computed nothing",
        });
    }
    Ok(report)
}

/// The joint state a record says was received.
fn state_of(r: &ControllerCycleRecord) -> JointState {
    let mut state =
        JointState::zeroed(usize::from(r.dof)).expect("a read record's dof fits the contract");
    state.seq = r.state_seq;
    state.stamp_ns = r.state_stamp_ns;
    state.status = r.state_status;
    state.q[..MAX_DOF].copy_from_slice(&r.q);
    state.qd[..MAX_DOF].copy_from_slice(&r.qd);
    state
}

fn copy_state(into: &mut ControllerCycleRecord, from: &ControllerCycleRecord) {
    into.state_seq = from.state_seq;
    into.state_stamp_ns = from.state_stamp_ns;
    into.q = from.q;
    into.qd = from.qd;
    into.state_status = from.state_status;
}

/// Fields the loop (not the control cycle) fills: timing and the command stamp.
fn copy_loop_fields(into: &mut ControllerCycleRecord, from: &ControllerCycleRecord) {
    into.slot_start_ns = from.slot_start_ns;
    into.wake_ns = from.wake_ns;
    into.publish_ns = from.publish_ns;
    into.lateness_ns = from.lateness_ns;
    into.compute_ns = from.compute_ns;
    into.skipped_before = from.skipped_before;
    into.command_stamp_ns = from.command_stamp_ns;
    into.flags = (into.flags & !LOOP_FLAGS) | (from.flags & LOOP_FLAGS);
}

fn mismatch(cycle: u64, diff: &FieldDifference) -> ReplayMismatch {
    ReplayMismatch {
        cycle,
        field: format!("{}.{}[{}]", diff.topic, diff.field, diff.index),
        recorded: f64::from_bits(diff.left_bits),
        replayed: f64::from_bits(diff.right_bits),
        recorded_bits: diff.left_bits,
        replayed_bits: diff.right_bits,
        following_differing: 0,
    }
}

fn describe_stop(k: u64, stop: &CycleStop) -> String {
    format!("replay stopped at cycle {k}: {stop}")
}

/// The outcome of re-simulating a plant log (`halc replay --plant`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlantReplayReport {
    /// Plant records checked.
    pub records: u64,
    /// Records whose state the re-simulation reproduced bit for bit.
    pub identical: u64,
    /// The first record that differs: `(seq, field, recorded, replayed)`.
    pub first_mismatch: Option<(u64, String, f64, f64)>,
    /// Warnings from reading the log.
    pub warnings: Vec<String>,
}

impl PlantReplayReport {
    /// Whether every record was reproduced.
    pub fn is_identical(&self) -> bool {
        self.first_mismatch.is_none() && self.identical == self.records
    }
}

/// Re-simulates a plant log from its recorded torques: starting at the configured initial
/// state, each record's `tau_applied` is integrated over one period with the plant's own model
/// and integrator (a disabled, braked arm holds its position instead), and the result must equal
/// the recorded state bit for bit.
pub fn replay_plant_log(path: &Path) -> Result<PlantReplayReport, ReplayError> {
    use halc::contract::StatusWord;
    use halc::model::Rk4;
    let log = LogReader::open(path)?;
    if log.role() != Role::Plant {
        return Err(ReplayError::NotAPlantLog {
            path: path.to_path_buf(),
        });
    }
    let experiment = log.experiment(None)?;
    let arm = experiment.plant_model();
    let dof = experiment.dof();
    let mut rk4 = Rk4::new(dof);
    let dt_s = experiment.dt_s();
    let substeps = experiment.substeps();
    let mut state = experiment.plant_initial_state();
    let mut report = PlantReplayReport {
        records: 0,
        identical: 0,
        first_mismatch: None,
        warnings: log.report().warnings.clone(),
    };
    for r in log.plant_cycles_iter()? {
        let r = &r?;
        if r.status.intersects(StatusWord::STOPPING) {
            continue; // the last word, published without a period
        }
        report.records += 1;
        let braked = r.status.intersects(StatusWord::DISABLED);
        if braked {
            state.qd.fill(0.0);
        } else {
            rk4.step(&arm, &mut state, &r.tau_applied[..dof], dt_s, substeps);
        }
        let mut mismatch = None;
        for j in 0..dof {
            if state.q[j].to_bits() != r.q[j].to_bits() {
                mismatch = Some((format!("q[{j}]"), r.q[j], state.q[j]));
                break;
            }
            // A braked state may be published before the brake has zeroed qd.
            if !braked && state.qd[j].to_bits() != r.qd[j].to_bits() {
                mismatch = Some((format!("qd[{j}]"), r.qd[j], state.qd[j]));
                break;
            }
        }
        match mismatch {
            None => report.identical += 1,
            Some((field, recorded, replayed)) => {
                if report.first_mismatch.is_none() {
                    report.first_mismatch = Some((r.seq, field, recorded, replayed));
                }
            }
        }
        // Continue from the recorded state so one difference does not cascade.
        state.q.as_mut_slice().copy_from_slice(&r.q[..dof]);
        state.qd.as_mut_slice().copy_from_slice(&r.qd[..dof]);
    }
    if report.records == 0 {
        return Err(ReplayError::NoCycles {
            path: path.to_path_buf(),
            what: "the log has no plant state published over a period",
        });
    }
    Ok(report)
}
