//! The in-process closed loop behind `halc sim` and the paper tests: the daemon's
//! [`ControlCycle`] against the simulated arm ([`SimArm`] behind a [`LocalDrive`]), lockstep.
//!
//! Cycle `k`: the drive's state `k` goes to [`ControlCycle::step`], a tracking cycle feeds the
//! summary, the observer sees the cycle, and the command advances the arm one period. This is
//! `halc launch --fast` without the IPC: the same states (`seq`, status bits, the drive's torque
//! clamping), the same records (loop timing zero), the same start-up (track, move to the start or
//! refuse) and the same stops, reported as the daemon reports them. No sleeping, no allocation
//! per cycle.

use nalgebra::DVector;
use thiserror::Error;

use crate::change::{
    AppliedChange, ChangeBuilder, ChangeSchedule, PreparedChange, ScheduledChange,
};
use crate::config::{Config, PlantClock};
use crate::contract::DescriptionError;
use crate::control::{ControllerKind, LawConfigError, LearningFilter};
use crate::drive::{DriveServerError, LocalDrive, SimArm};
use crate::experiment::{drive_description, Experiment, ExperimentError};
use crate::fault::FaultKind;
use crate::model::{ArmDynamics as _, ArmState};
use crate::node::{ControlCycle, CycleOutput, CycleStop};
use crate::plant::PLANT_DRIVE_NAME;
use crate::record::ControllerCycleRecord;
use crate::summary::{CycleSample, RunSummary, SummaryBuilder};

/// Why a run could not start.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimError {
    /// The run length is not positive and finite.
    #[error("duration {duration_s} s must be positive and finite")]
    InvalidDuration {
        /// The offending duration [s].
        duration_s: f64,
    },
    /// The control law refused its configuration.
    #[error("controller: {0}")]
    Law(#[from] LawConfigError),
    /// The config does not describe a valid drive.
    #[error("drive description: {0}")]
    Description(#[from] DescriptionError),
    /// The simulated arm does not fit its description.
    #[error(transparent)]
    Drive(#[from] DriveServerError),
    /// A scheduled change was refused.
    #[error("changes file entry change[{index}] (at_s = {at_s} s): {message}")]
    Change {
        /// The entry (0-based).
        index: usize,
        /// Its time [s].
        at_s: f64,
        /// Why it was refused ([`crate::change::ChangeError`]'s message).
        message: String,
    },
}

/// One completed cycle, as the observer sees it.
#[derive(Debug, Clone, Copy)]
pub struct SimCycle<'a> {
    /// Cycle index (approach cycles included).
    pub k: u64,
    /// What [`ControlCycle::step`] produced: the command and the cycle's record.
    pub output: &'a CycleOutput,
    /// The arm's true state the cycle measured.
    pub plant: &'a ArmState,
    /// Control period [s].
    pub dt_s: f64,
}

impl SimCycle<'_> {
    /// The cycle's record, as the daemon logs it (loop-timing fields zero).
    pub fn record(&self) -> &ControllerCycleRecord {
        &self.output.record
    }

    /// Trajectory time [s] of a tracking cycle (`None` during the approach to `q_d(0)`).
    pub fn t_s(&self) -> Option<f64> {
        self.output
            .tracking
            .then_some(self.output.k_tracking as f64 * self.dt_s)
    }

    /// The summary sample of a tracking cycle.
    pub fn summary_sample(&self) -> Option<CycleSample<'_>> {
        self.output.tracking.then(|| {
            self.output
                .summary_sample(self.dt_s, self.output.k_tracking)
        })
    }
}

/// The stop that ended a run early.
#[derive(Debug, Clone, PartialEq)]
pub struct SimFault {
    /// The cycle that stopped.
    pub k: u64,
    /// Trajectory time of the stop [s] (0 before tracking started), as the daemon reports it.
    pub t_s: f64,
    /// Why.
    pub stop: CycleStop,
}

impl SimFault {
    /// `tracking_error`, `state_out_of_range`, `not_at_start`, ... ([`CycleStop::kind`]).
    pub fn kind(&self) -> FaultKind {
        self.stop.kind()
    }
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct SimOutcome {
    /// Tracking cycles run (the summary's `cycles`).
    pub cycles: u64,
    /// Why the run stopped early, if it did.
    pub fault: Option<SimFault>,
    /// The per-period summary (the `halc sim --json` object).
    pub summary: RunSummary,
    /// The final parameter estimate.
    pub theta_hat: DVector<f64>,
    /// The plant's true parameters.
    pub theta_true: Vec<f64>,
    /// The plant's state at the end of the run.
    pub final_state: ArmState,
    /// The scheduled changes applied, in order.
    pub changes: Vec<AppliedChange>,
}

/// Runs `experiment` (`[run] duration_s` of tracking after any approach), calling `observer`
/// once per completed cycle.
pub fn run_sim(
    experiment: &Experiment,
    observer: &mut impl FnMut(&SimCycle<'_>),
) -> Result<SimOutcome, SimError> {
    run_sim_with_changes(experiment, &ChangeSchedule::default(), observer)
}

/// [`run_sim`] applying `schedule`'s changes, each before the cycle at its trajectory time
/// (one at 0 s before the first cycle), through the same [`ControlCycle::apply_change`] as the
/// daemon.
///
/// The whole schedule is validated and prepared first ([`check_schedule`]): a bad entry is an
/// error before the first cycle runs.
pub fn run_sim_with_changes(
    experiment: &Experiment,
    schedule: &ChangeSchedule,
    observer: &mut impl FnMut(&SimCycle<'_>),
) -> Result<SimOutcome, SimError> {
    let config = &experiment.config;
    let duration_s = config.run.duration_s;
    if !(duration_s.is_finite() && duration_s > 0.0) {
        return Err(SimError::InvalidDuration { duration_s });
    }
    // The in-process arm is a lockstep drive: trajectory time counts commands.
    let mut lockstep = experiment.clone();
    lockstep.config.plant.clock = PlantClock::Lockstep;
    let mut cycle = ControlCycle::new(&lockstep)?;
    let description = drive_description(config, PLANT_DRIVE_NAME, PlantClock::Lockstep)?;
    let period_ns = description.period_ns;
    let arm = SimArm::new(
        experiment.plant_model(),
        experiment.plant_initial_state(),
        experiment.substeps(),
    );
    let mut drive = LocalDrive::new(arm, &description)?;
    let dt_s = experiment.dt_s();
    let mut summary = SummaryBuilder::for_trajectory(
        &experiment.trajectory,
        &experiment.joint_names(),
        config.controller.kind,
        duration_s,
    );
    let total = experiment.cycles();
    let mut state = *drive.start(0);
    let mut tracking_cycles = 0;
    let mut fault = None;
    let mut k = 0u64;
    check_schedule(&lockstep, schedule)?;
    let mut changes = ChangeBuilder::new(&lockstep);
    let mut scheduled = schedule.changes.iter().peekable();
    let mut applied = Vec::with_capacity(schedule.changes.len());
    while tracking_cycles < total {
        while let Some(next) = scheduled
            .next_if(|c| c.at_k == 0 || cycle.next_tracking_cycle(k).is_some_and(|kt| kt >= c.at_k))
        {
            let mut change = prepare_entry(&mut changes, next)?;
            let ack = cycle.apply_change(k, &mut change, &mut summary);
            changes.commit(&ack);
            applied.extend(change.applied_change());
        }
        let out = match cycle.step(k, &state) {
            Ok(out) => out,
            Err(stop) => {
                // As the daemon: the fault's time is the trajectory time of the cycle.
                fault = Some(SimFault {
                    k,
                    t_s: cycle.tracking_cycle_at(k) as f64 * dt_s,
                    stop,
                });
                break;
            }
        };
        if out.tracking {
            // Samples come in order inside the configured duration.
            let _ = summary.push(&out.summary_sample(dt_s, out.k_tracking));
            tracking_cycles = out.k_tracking + 1;
        }
        observer(&SimCycle {
            k,
            output: &out,
            plant: drive.drive().state(),
            dt_s,
        });
        k += 1;
        state = *drive.step(&out.command, k * period_ns);
    }
    if let Some(f) = &fault {
        summary.set_fault(f.kind(), f.t_s, f.stop.to_string());
    }
    let theta_hat = cycle.theta_hat().clone();
    let theta_true = drive.drive().model().true_parameters();
    let summary = summary.finish(theta_hat.as_slice(), theta_true.as_slice());
    Ok(SimOutcome {
        cycles: summary.cycles,
        fault,
        summary,
        theta_hat,
        theta_true,
        final_state: drive.drive().state().clone(),
        changes: applied,
    })
}

/// The paper's experiment (`config/paper.toml`, [`Config::paper_default`]) with controller
/// `kind` and learning filter `filter`: what `halc sim` runs from that file.
pub fn paper_experiment(
    kind: ControllerKind,
    filter: LearningFilter,
) -> Result<Experiment, ExperimentError> {
    let mut config = Config::paper_default();
    config.controller.kind = kind;
    config.controller.learning_filter = filter;
    Experiment::new(&config)
}

/// Validates and prepares every entry of `schedule` in order, each on top of the ones before it
/// (their switches anchored at their entry's time, as the run applies them), without running a
/// cycle: the first refused entry is [`SimError::Change`], naming the entry and the key.
pub fn check_schedule(experiment: &Experiment, schedule: &ChangeSchedule) -> Result<(), SimError> {
    let mut changes = ChangeBuilder::new(experiment);
    let dt_s = experiment.dt_s();
    for next in &schedule.changes {
        let mut change = prepare_entry(&mut changes, next)?;
        changes.commit(&change.rehearse(next.at_k, next.at_k > 0, dt_s));
    }
    Ok(())
}

/// Prepares schedule entry `next` at its own trajectory time; a refusal names the entry.
fn prepare_entry(
    changes: &mut ChangeBuilder,
    next: &ScheduledChange,
) -> Result<Box<PreparedChange>, SimError> {
    changes.set_trajectory_time(next.at_s);
    changes
        .prepare(&next.request)
        .map_err(|source| SimError::Change {
            index: next.index,
            at_s: next.at_s,
            message: source.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::StartupPolicy;
    use crate::record::cycle_flags;

    fn paper(kind: ControllerKind, duration_s: f64) -> Experiment {
        let mut experiment = paper_experiment(kind, LearningFilter::ZeroPhase3).unwrap();
        experiment.config.run.duration_s = duration_s;
        experiment
    }

    #[test]
    fn a_short_run_reports_every_cycle_to_the_observer_and_the_summary() {
        let mut seen = 0u64;
        let mut last_k = None;
        let out = run_sim(&paper(ControllerKind::Hybrid, 5.0), &mut |c: &SimCycle<
            '_,
        >| {
            seen += 1;
            last_k = Some(c.k);
            assert_eq!(c.t_s(), Some(c.k as f64 * 1e-3));
            let r = c.record();
            assert_eq!((r.cycle, r.state_seq, r.command_seq), (c.k, c.k, c.k + 1));
            assert_eq!(&r.q[..2], c.plant.q.as_slice());
            assert_eq!((r.slot_start_ns, r.publish_ns, r.compute_ns), (0, 0, 0));
        })
        .unwrap();
        assert_eq!((seen, out.cycles, last_k), (5000, 5000, Some(4999)));
        assert!(out.fault.is_none() && out.summary.fault.is_none());
        assert_eq!(out.summary.joints[0].periods.len(), 2);
        assert_eq!(out.summary.joints[1].periods.len(), 2);
        assert_eq!(out.summary.theta_true, out.theta_true);
    }

    #[test]
    fn a_tight_error_limit_stops_the_run_with_the_daemons_fault() {
        let mut experiment = paper(ControllerKind::Pd, 10.0);
        experiment.law_config.error_limit_rad = DVector::from_vec(vec![0.01, 1.0]);
        let out = run_sim(&experiment, &mut |_: &SimCycle<'_>| {}).unwrap();
        let fault = out.fault.expect("the run must fault");
        assert_eq!(fault.kind(), FaultKind::TrackingError);
        assert_eq!(out.cycles, fault.k);
        let f = out.summary.fault.unwrap();
        assert_eq!((f.kind.as_str(), f.t_s), ("tracking_error", fault.t_s));
        assert_eq!(f.message, fault.stop.to_string());
        assert!(f.message.contains("joint index 0"), "{}", f.message);
    }

    #[test]
    fn away_from_the_start_it_moves_there_first_or_refuses() {
        let mut experiment = paper(ControllerKind::Hybrid, 1.0);
        experiment.config.plant.q0_rad = vec![0.3, -0.2];
        experiment.config.safety.move_time_s = 0.5;
        let mut approach = 0;
        let out = run_sim(&experiment, &mut |c: &SimCycle<'_>| {
            approach += u64::from(c.record().flags & cycle_flags::APPROACH != 0);
        })
        .unwrap();
        assert!(out.fault.is_none());
        assert_eq!((approach, out.cycles), (500, 1000));

        experiment.config.safety.startup = StartupPolicy::Refuse;
        let out = run_sim(&experiment, &mut |_: &SimCycle<'_>| panic!("no cycle")).unwrap();
        let fault = out.fault.unwrap();
        assert_eq!(
            (fault.kind(), fault.k, fault.t_s),
            (FaultKind::NotAtStart, 0, 0.0)
        );
        assert_eq!(out.cycles, 0);
        assert_eq!(out.final_state.q.as_slice(), &[0.3, -0.2]);
    }

    #[test]
    fn a_bad_duration_is_refused() {
        let experiment = paper(ControllerKind::Pd, f64::NAN);
        assert!(matches!(
            run_sim(&experiment, &mut |_: &SimCycle<'_>| {}),
            Err(SimError::InvalidDuration { .. })
        ));
    }
}
