//! How a controller run ended: the cause, its fault kind, and the one mapping to the event that
//! records it.

use serde::Serialize;

use crate::contract::{ContractReceiveError, ContractSendError, ContractWaitError};
use crate::fault::FaultKind;
use crate::record::{EventCode, Severity};

/// Why a run ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum StopCause {
    /// All configured cycles ran.
    Completed,
    /// SIGINT / SIGTERM (or the caller's stop flag): an orderly stop.
    Interrupted {
        /// The cycle at which the stop was seen.
        k: u64,
    },
    /// The drive stopped in order (a state with `STOPPING` and no fault bit): an orderly stop.
    DriveStopped {
        /// The cycle at which the `STOPPING` state arrived.
        k: u64,
        /// That state's sequence number.
        seq: u64,
    },
    /// The cycle refused to go on (control fault, drive fault bit, bad state, not at start).
    Fault {
        /// The cycle.
        k: u64,
        /// `CycleStop::kind`.
        fault: FaultKind,
        /// The full message.
        message: String,
    },
    /// Too many consecutive deadline misses.
    Misses {
        /// The cycle.
        k: u64,
        /// The full message naming the figures.
        message: String,
    },
    /// No fresh state for `state_timeout_cycles` cycles (real time), or none within one wait of
    /// `max(state_timeout_cycles` periods`, 500 ms)` (fast mode).
    StateTimeout {
        /// The cycle.
        k: u64,
        /// Consecutive cycles (loop slots, skipped ones included) without a fresh state.
        cycles: u64,
        /// Wall time waited without a fresh state [ms] (cycles x period in real time).
        waited_ms: u64,
        /// Whether the drive's node was still alive.
        drive_alive: bool,
    },
    /// The log's writer thread stopped (its error ends the run after the torque-off): the run
    /// does not go on unrecorded.
    Recording {
        /// The cycle at which the loop saw it.
        k: u64,
    },
    /// Publishing or waiting failed in the IPC layer.
    Ipc {
        /// The cycle.
        k: u64,
        /// The error (`message` in JSON: its text).
        #[serde(rename = "message", serialize_with = "serialize_display")]
        error: IpcFault,
    },
}

/// The IPC failure that stopped a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum IpcFault {
    /// Publishing a command failed.
    #[error("publishing the command failed: {0}")]
    Send(#[source] ContractSendError),
    /// Waiting for a state failed (fast mode).
    #[error("waiting for a state failed: {0}")]
    Wait(#[source] ContractWaitError),
    /// Reading the newest state failed.
    #[error("receiving the state failed: {0}")]
    Receive(#[source] ContractReceiveError),
}

fn serialize_display<S: serde::Serializer>(
    value: &impl core::fmt::Display,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    serializer.collect_str(value)
}

impl StopCause {
    /// Whether the run ended as intended (exit code 0).
    pub fn is_success(&self) -> bool {
        matches!(
            self,
            StopCause::Completed | StopCause::Interrupted { .. } | StopCause::DriveStopped { .. }
        )
    }

    /// The cycle the run stopped at (`None` for a completed run).
    pub fn cycle(&self) -> Option<u64> {
        match self {
            StopCause::Completed => None,
            StopCause::Interrupted { k }
            | StopCause::DriveStopped { k, .. }
            | StopCause::Fault { k, .. }
            | StopCause::Misses { k, .. }
            | StopCause::StateTimeout { k, .. }
            | StopCause::Recording { k }
            | StopCause::Ipc { k, .. } => Some(*k),
        }
    }

    /// The fault that ended the run (`None` for an orderly end).
    pub fn fault_kind(&self) -> Option<FaultKind> {
        match self {
            StopCause::Fault { fault, .. } => Some(*fault),
            StopCause::Misses { .. } => Some(FaultKind::DeadlineMisses),
            StopCause::StateTimeout { .. } => Some(FaultKind::StateTimeout),
            StopCause::Ipc { .. } => Some(FaultKind::Ipc),
            StopCause::Recording { .. } => Some(FaultKind::Recording),
            StopCause::Completed
            | StopCause::Interrupted { .. }
            | StopCause::DriveStopped { .. } => None,
        }
    }

    /// The code and severity of the event that records how the run ended: the one mapping from
    /// stop causes to event codes.
    pub fn event(&self) -> (EventCode, Severity) {
        let code = match self {
            StopCause::Completed
            | StopCause::Interrupted { .. }
            | StopCause::DriveStopped { .. } => {
                return (EventCode::StopRequested, Severity::Info);
            }
            StopCause::StateTimeout {
                drive_alive: false, ..
            } => EventCode::PeerDead,
            StopCause::Fault { fault, .. } => match fault {
                FaultKind::DriveFault => EventCode::PlantFault,
                FaultKind::InvalidState | FaultKind::StateOutOfRange => EventCode::StateOutOfRange,
                FaultKind::TrackingError
                | FaultKind::NonFinite
                | FaultKind::InvalidPeriod
                | FaultKind::MemoryCapacity
                | FaultKind::NotAtStart
                | FaultKind::DeadlineMisses => EventCode::ControlFault,
                FaultKind::StateTimeout => EventCode::StateTimeout,
                FaultKind::Ipc | FaultKind::Recording => EventCode::Other,
                FaultKind::TorqueRate
                | FaultKind::SustainedSaturation
                | FaultKind::ParameterNorm => EventCode::SafetyMonitor,
            },
            StopCause::Misses { .. } => EventCode::ControlFault,
            StopCause::StateTimeout { .. } => EventCode::StateTimeout,
            StopCause::Ipc { .. } | StopCause::Recording { .. } => EventCode::Other,
        };
        (code, Severity::Fault)
    }

    /// One line for the operator.
    pub fn describe(&self) -> String {
        match self {
            StopCause::Completed => "completed".into(),
            StopCause::Interrupted { k } => format!("stopped by signal at cycle {k}"),
            StopCause::DriveStopped { k, seq } => {
                format!("the drive stopped in order (STOPPING in state {seq}) at cycle {k}")
            }
            StopCause::Fault { message, .. } => message.clone(),
            StopCause::Misses { message, .. } => message.clone(),
            StopCause::StateTimeout {
                k,
                cycles,
                waited_ms,
                drive_alive,
            } => format!(
                "no fresh joint state for {cycles} cycles ({waited_ms} ms) at cycle {k}; the drive \
                 is {}",
                if *drive_alive {
                    "alive but silent"
                } else {
                    "gone (its node is dead or closed)"
                }
            ),
            StopCause::Ipc { k, error } => format!("IPC failure at cycle {k}: {error}"),
            StopCause::Recording { k } => format!(
                "the log's writer stopped at cycle {k} (its error follows); the run is not \
                 continued unrecorded"
            ),
        }
    }

    /// The event text (at most [`crate::record::EVENT_TEXT_CAPACITY`] bytes are kept, so the cause
    /// comes first and the cycle early).
    pub fn event_text(&self) -> String {
        match self {
            StopCause::Completed => "run completed".to_owned(),
            StopCause::StateTimeout {
                k,
                cycles,
                waited_ms,
                drive_alive,
            } => format!(
                "state timeout at cycle {k}: no fresh state for {cycles} cycles ({waited_ms} ms); drive {}",
                if *drive_alive { "alive" } else { "dead" }
            ),
            other => other.describe(),
        }
    }
}
