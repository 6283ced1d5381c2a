//! The controller's check of the drive it connected to: the drive's [`DriveDescription`]
//! against the config, before the first command.
//!
//! What must agree is what the control law's arithmetic depends on: the number of joints, their
//! names (joint `j` of the config must be joint `j` of the drive) and the period (`dt` of the
//! law and the trajectory). Every difference is listed in one [`DriveMismatch`]. The drive's
//! clock is not compared: the controller takes its time base from the drive (see
//! `ControlCycle`), whatever the config's `[plant] clock` says (that key configures plant-sim).

use core::fmt;

use crate::config::Config;
use crate::contract::DriveDescription;

/// One way the drive differs from the config.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Difference {
    /// Number of joints.
    Dof {
        /// The drive's.
        drive: usize,
        /// The config's arm's.
        config: usize,
    },
    /// The name of one joint.
    JointName {
        /// The joint.
        joint: usize,
        /// The drive's name.
        drive: String,
        /// The config's `[[trajectory.joint]] name`.
        config: String,
    },
    /// The control period.
    Period {
        /// The drive's [ns].
        drive_ns: u64,
        /// The config's `[loop] rate_hz` as a period [ns].
        config_ns: u64,
    },
}

impl fmt::Display for Difference {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Difference::Dof { drive, config } => write!(
                f,
                "dof: the drive has {drive} joints, the config's arm has {config}"
            ),
            Difference::JointName {
                joint,
                drive,
                config,
            } => write!(
                f,
                "joint {joint}: the drive calls it `{drive}`, the config \
                 (trajectory.joint[{joint}].name) `{config}`"
            ),
            Difference::Period {
                drive_ns,
                config_ns,
            } => write!(
                f,
                "period: the drive runs at {drive_ns} ns ({} Hz), the config's loop.rate_hz \
                 gives {config_ns} ns ({} Hz)",
                1e9 / *drive_ns as f64,
                1e9 / *config_ns as f64
            ),
        }
    }
}

/// The drive's description contradicts the config: every difference found.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "the drive '{drive}' of robot `{robot}` does not match the config: {}; fix the config or \
     the drive (no command was sent)",
    join(differences)
)]
pub struct DriveMismatch {
    /// Robot name.
    pub robot: String,
    /// The drive's name (from its description).
    pub drive: String,
    /// What differs, in the order dof, joint names, period.
    pub differences: Vec<Difference>,
}

fn join(differences: &[Difference]) -> String {
    differences
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join("; ")
}

/// Compares a valid description with `config`: dof, joint names (only when the dof agrees)
/// and period.
pub fn check_drive(description: &DriveDescription, config: &Config) -> Result<(), DriveMismatch> {
    let mut differences = Vec::new();
    let dof = config.dof();
    if description.dof() != dof {
        differences.push(Difference::Dof {
            drive: description.dof(),
            config: dof,
        });
    } else {
        for (joint, (drive, config)) in description
            .joint_names()
            .zip(config.trajectory.joint_names())
            .enumerate()
        {
            if drive != config {
                differences.push(Difference::JointName {
                    joint,
                    drive: drive.to_owned(),
                    config: config.to_owned(),
                });
            }
        }
    }
    if description.period_ns != config.control_loop.period_ns {
        differences.push(Difference::Period {
            drive_ns: description.period_ns,
            config_ns: config.control_loop.period_ns,
        });
    }
    if differences.is_empty() {
        Ok(())
    } else {
        Err(DriveMismatch {
            robot: config.robot.name.clone(),
            drive: description.drive_name().to_owned(),
            differences,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::PlantClock;
    use crate::experiment::drive_description;

    #[test]
    fn the_paper_config_matches_the_drive_it_describes_whatever_the_clock() {
        let config = Config::paper_default();
        for clock in [PlantClock::Lockstep, PlantClock::Realtime] {
            let d = drive_description(&config, "sim-arm", clock).unwrap();
            assert_eq!(check_drive(&d, &config), Ok(()));
        }
    }

    #[test]
    fn every_difference_is_listed_in_one_error() {
        let config = Config::paper_default();
        let mut other = config.clone();
        other.trajectory.joints[1].name = "elbow".into();
        other.control_loop.period_ns = 2_000_000;
        let d = drive_description(&other, "bench", PlantClock::Lockstep).unwrap();
        let err = check_drive(&d, &config).unwrap_err();
        assert_eq!(err.differences.len(), 2);
        assert_eq!(
            err.to_string(),
            "the drive 'bench' of robot `paper-arm` does not match the config: joint 1: the \
             drive calls it `elbow`, the config (trajectory.joint[1].name) `joint2`; period: the \
             drive runs at 2000000 ns (500 Hz), the config's loop.rate_hz gives 1000000 ns (1000 \
             Hz); fix the config or the drive (no command was sent)"
        );
    }

    #[test]
    fn a_dof_difference_is_reported_without_the_names() {
        let config = Config::paper_default();
        let d = crate::contract::DriveDescription::builder(
            "three",
            crate::contract::DriveClock::Lockstep,
        )
        .period_ns(1_000_000)
        .watchdog_ms(100)
        .joints(&["joint1", "joint2", "joint3"], &[1.0; 3])
        .build()
        .unwrap();
        let err = check_drive(&d, &config).unwrap_err();
        assert_eq!(
            err.differences,
            vec![Difference::Dof {
                drive: 3,
                config: 2
            }]
        );
        assert!(err
            .to_string()
            .contains("dof: the drive has 3 joints, the config's arm has 2"));
    }
}
