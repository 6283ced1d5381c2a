//! `halc compare`: the four controllers (pd, adaptive, learning, hybrid) run in-process on the same
//! plant, gains and trajectory, side by side.
//!
//! Each controller is the config with only `controller.kind` replaced, built through
//! [`Experiment`] and run with [`run_sim`] (the code of `halc sim`), one thread per controller.
//! The table has, per controller and joint, the metrics of the joint's final trajectory period
//! (max |error|, RMS of `U_a`, `U_l`, `U_pd`), the RMS error over the whole run (computed by a
//! [`SummaryBuilder`] with one window covering the run), and the fault if the run stopped.
//! [`compare_figure`] draws the error envelope of every controller, one panel per joint, on a log
//! scale: max |q - q_d| over each of the joint's trajectory periods (the summary's
//! `max_abs_error`), as a step line.

use std::fmt;
use std::path::{Path, PathBuf};

use halc::config::{Config, ConfigError, Overrides};
use halc::control::ControllerKind;
use halc::experiment::{Experiment, ExperimentError};
use halc::sim::{run_sim, SimCycle, SimError};
use halc::summary::{FaultSummary, SummaryBuilder};
use halc::trajectory::PeriodWindow;
use serde::Serialize;
use thiserror::Error;

use crate::plot::{save_time_figure, Panel, PlotError, Series, Stroke, TimeFigure};

/// The controllers compared, in table order.
pub const CONTROLLERS: [ControllerKind; 4] = [
    ControllerKind::Pd,
    ControllerKind::Adaptive,
    ControllerKind::Learning,
    ControllerKind::Hybrid,
];

/// File stem of the comparison figure (`.png` and `.svg`).
pub const COMPARE_FIGURE_STEM: &str = "compare_error_envelope";

/// Why the comparison could not be run.
#[derive(Debug, Error)]
pub enum CompareError {
    /// The config with one of the controllers is invalid (e.g. unproven gains for learning).
    #[error("config for controller {controller}: {source}")]
    Config {
        /// The controller whose config was refused.
        controller: ControllerKind,
        /// Why.
        source: Box<ConfigError>,
    },
    /// The experiment could not be built.
    #[error("controller {controller}: {source}")]
    Experiment {
        /// The controller.
        controller: ControllerKind,
        /// Why.
        source: Box<ExperimentError>,
    },
    /// The sim could not start.
    #[error("controller {controller}: {source}")]
    Sim {
        /// The controller.
        controller: ControllerKind,
        /// Why.
        source: SimError,
    },
    /// A comparison thread panicked.
    #[error("the run of controller {controller} panicked")]
    Panicked {
        /// The controller.
        controller: ControllerKind,
    },
}

/// The comparison table (`halc compare --json`) and the envelope data of its figure.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// Run length [s].
    pub duration_s: f64,
    /// Control period [s].
    pub period_s: f64,
    /// One row per controller, in [`CONTROLLERS`] order.
    pub controllers: Vec<ControllerRow>,
    /// Error envelopes for [`compare_figure`] (not serialised).
    #[serde(skip)]
    pub envelopes: Vec<ErrorEnvelope>,
}

/// One controller's results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ControllerRow {
    /// The controller.
    pub controller: ControllerKind,
    /// Cycles run.
    pub cycles: u64,
    /// Why the run stopped early, if it did.
    pub fault: Option<FaultSummary>,
    /// Per-joint metrics.
    pub joints: Vec<JointRow>,
}

/// One joint's metrics under one controller.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointRow {
    /// Joint name.
    pub name: String,
    /// The final period window `[start, end)` [s] (the last one with samples).
    pub final_period_s: [f64; 2],
    /// `max |q - q_d|` over the final period [rad].
    pub final_max_abs_error: f64,
    /// RMS of `q - q_d` over the whole run [rad].
    pub rms_error: f64,
    /// RMS of `U_a` over the final period [Nm].
    pub final_rms_u_adaptive: f64,
    /// RMS of `U_l` over the final period [Nm].
    pub final_rms_u_learning: f64,
    /// RMS of `U_pd` over the final period [Nm].
    pub final_rms_u_pd: f64,
}

/// `max |q - q_d|` per trajectory period of one controller's run, per joint, as a step line.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorEnvelope {
    /// The controller.
    pub controller: ControllerKind,
    /// Per joint: the points (t [s], max |error| [rad]) of the step line, two per period (its
    /// start and end).
    pub joints: Vec<Vec<(f64, f64)>>,
}

/// Runs the four controllers on `config`'s plant, gains and trajectory (see the module docs).
pub fn compare(config: &Config) -> Result<Comparison, CompareError> {
    let results: Vec<Result<(ControllerRow, ErrorEnvelope), CompareError>> =
        std::thread::scope(|scope| {
            let handles: Vec<_> = CONTROLLERS
                .iter()
                .map(|&kind| (kind, scope.spawn(move || run_one(config, kind))))
                .collect();
            handles
                .into_iter()
                .map(|(controller, h)| {
                    h.join()
                        .unwrap_or(Err(CompareError::Panicked { controller }))
                })
                .collect()
        });
    let mut controllers = Vec::with_capacity(CONTROLLERS.len());
    let mut envelopes = Vec::with_capacity(CONTROLLERS.len());
    for r in results {
        let (row, envelope) = r?;
        controllers.push(row);
        envelopes.push(envelope);
    }
    Ok(Comparison {
        duration_s: config.run.duration_s,
        period_s: config.control_loop.period_s(),
        controllers,
        envelopes,
    })
}

fn run_one(
    config: &Config,
    controller: ControllerKind,
) -> Result<(ControllerRow, ErrorEnvelope), CompareError> {
    let config = config
        .clone()
        .with_overrides(&Overrides {
            controller: Some(controller),
            duration_s: None,
        })
        .map_err(|source| CompareError::Config {
            controller,
            source: Box::new(source),
        })?;
    let experiment = Experiment::new(&config).map_err(|source| CompareError::Experiment {
        controller,
        source: Box::new(source),
    })?;
    let duration_s = config.run.duration_s;
    let names = experiment.joint_names();
    let whole_run = vec![PeriodWindow {
        start_s: 0.0,
        end_s: duration_s,
    }];
    let mut overall = SummaryBuilder::new(
        controller,
        experiment.dt_s(),
        duration_s,
        names
            .iter()
            .map(|n| (n.clone(), whole_run.clone()))
            .collect(),
    );
    let mut observer = |c: &SimCycle<'_>| {
        // The window covers every tracking cycle, so a sample in order is always accepted.
        if let Some(sample) = c.summary_sample() {
            let _ = overall.push(&sample);
        }
    };
    let outcome = run_sim(&experiment, &mut observer)
        .map_err(|source| CompareError::Sim { controller, source })?;
    let cycles_run = outcome.cycles;
    let overall = overall.finish(&[], &[]);
    let joints = outcome
        .summary
        .joints
        .iter()
        .zip(&overall.joints)
        .map(|(joint, whole)| {
            let last = joint.periods.last();
            JointRow {
                name: joint.name.clone(),
                final_period_s: last.map_or([0.0, 0.0], |p| [p.start_s, p.end_s]),
                final_max_abs_error: last.map_or(f64::NAN, |p| p.max_abs_error),
                rms_error: whole.periods.first().map_or(f64::NAN, |p| p.rms_error),
                final_rms_u_adaptive: last.map_or(f64::NAN, |p| p.rms_u_adaptive),
                final_rms_u_learning: last.map_or(f64::NAN, |p| p.rms_u_learning),
                final_rms_u_pd: last.map_or(f64::NAN, |p| p.rms_u_pd),
            }
        })
        .collect();
    let envelope = ErrorEnvelope {
        controller,
        joints: outcome
            .summary
            .joints
            .iter()
            .map(|joint| {
                joint
                    .periods
                    .iter()
                    .flat_map(|p| [(p.start_s, p.max_abs_error), (p.end_s, p.max_abs_error)])
                    .collect()
            })
            .collect(),
    };
    Ok((
        ControllerRow {
            controller,
            cycles: cycles_run,
            fault: outcome.summary.fault,
            joints,
        },
        envelope,
    ))
}

/// Writes the comparison figure `compare_error_envelope.{png,svg}` into `out_dir` (created if
/// needed): one panel per joint, one step line per controller, `max |q - q_d|` per trajectory
/// period on a log scale. Returns the files written.
pub fn compare_figure(comparison: &Comparison, out_dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    let colors = [
        plotters::style::RGBColor(120, 120, 120),
        plotters::style::RGBColor(31, 95, 170),
        plotters::style::RGBColor(230, 130, 20),
        plotters::style::RGBColor(200, 30, 30),
    ];
    let names: Vec<&str> = comparison
        .controllers
        .first()
        .map(|r| r.joints.iter().map(|j| j.name.as_str()).collect())
        .unwrap_or_default();
    let panels = names
        .iter()
        .enumerate()
        .map(|(j, name)| Panel {
            title: (*name).to_string(),
            y_label: "max |q - q_d| over the period [rad]".to_string(),
            series: comparison
                .envelopes
                .iter()
                .zip(colors.iter().cycle())
                .map(|(env, &color)| Series {
                    label: env.controller.to_string(),
                    color,
                    stroke: Stroke::Solid,
                    points: env.joints.get(j).cloned().unwrap_or_default(),
                })
                .collect(),
        })
        .collect();
    let figure = TimeFigure {
        title: "Tracking error per trajectory period: pd, adaptive, learning, hybrid".to_string(),
        panels,
        log_y: true,
        markers: Vec::new(),
    };
    save_time_figure(out_dir, COMPARE_FIGURE_STEM, &figure)
}

impl fmt::Display for Comparison {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} controllers, same plant, gains and trajectory, {} s at {} ms",
            self.controllers.len(),
            self.duration_s,
            self.period_s * 1e3
        )?;
        writeln!(
            f,
            "final = the joint's last trajectory period; rms e over the whole run\n"
        )?;
        // The joint column fits the longest name (URDF joints are long: `shoulder_lift_joint`).
        let width = self
            .controllers
            .iter()
            .flat_map(|row| row.joints.iter().map(|j| j.name.len()))
            .fold(8, usize::max);
        writeln!(
            f,
            "{:<10} {:<width$} {:>15} {:>14} {:>13} {:>14} {:>14} {:>15}  fault",
            "controller",
            "joint",
            "final period[s]",
            "max|e| [rad]",
            "rms e [rad]",
            "rms U_a [Nm]",
            "rms U_l [Nm]",
            "rms U_pd [Nm]"
        )?;
        for row in &self.controllers {
            for (i, j) in row.joints.iter().enumerate() {
                let fault = match (&row.fault, i) {
                    (Some(fault), 0) => format!("{} at {} s", fault.kind, fault.t_s),
                    (None, 0) => "none".to_string(),
                    _ => String::new(),
                };
                writeln!(
                    f,
                    "{:<10} {:<width$} {:>15} {:>14.4e} {:>13.4e} {:>14.4} {:>14.4} {:>15.4}  {}",
                    if i == 0 {
                        row.controller.to_string()
                    } else {
                        String::new()
                    },
                    j.name,
                    format!("{}-{}", j.final_period_s[0], j.final_period_s[1]),
                    j.final_max_abs_error,
                    j.rms_error,
                    j.final_rms_u_adaptive,
                    j.final_rms_u_learning,
                    j.final_rms_u_pd,
                    fault
                )?;
            }
        }
        Ok(())
    }
}
