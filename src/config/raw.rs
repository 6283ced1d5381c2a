//! The raw configuration: exactly what a TOML file says, before validation.
//!
//! Every table is `deny_unknown_fields`, so a misspelt key is an error rather than a silently
//! ignored line. Missing keys take the paper's values (the `Default` impls below are the single
//! place those values live, with the `TWO_LINK_*` limits that a URDF arm takes from its URDF
//! instead), so an empty file is the paper's experiment. Segments are parsed by
//! [`RawSegment`] (not by `trajectory::SegmentSpec`, whose internally tagged shape would need
//! `flatten`, which disables unknown-key rejection) and converted during validation.
//!
//! The raw form is also what [`super::Config::to_toml_string`] serialises: `From<&Config>` writes
//! every resolved value explicitly.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::{
    error::from_deserialize_error, AdaptationGain, ArmModelKind, Config, ConfigError, PlantClock,
    RtConfig, Scheduler, StartupPolicy, UrdfSource,
};
use crate::control::{ControllerKind, LearningFilter};
use crate::trajectory::{SegmentSpec, ShapeSpec};

/// The whole document.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields, expecting = "a halc config document")]
pub struct RawConfig {
    /// Where the text came from (a file name), named in errors; not a key of the file.
    #[serde(skip)]
    pub origin: String,
    /// The folder relative file names (`robot.urdf.file`) are resolved from; not a key.
    #[serde(skip)]
    pub base_dir: Option<std::path::PathBuf>,
    /// Where the URDF files are read from; not a key.
    #[serde(skip)]
    pub urdf_source: UrdfSource,
    /// `[robot]`.
    pub robot: RawRobot,
    /// `[run]`.
    pub run: RawRun,
    /// `[loop]`.
    #[serde(rename = "loop")]
    pub control_loop: RawLoop,
    /// `[rt]`.
    pub rt: RawRt,
    /// `[controller]`.
    pub controller: RawController,
    /// `[safety]`.
    pub safety: RawSafety,
    /// `[trajectory]`; absent means the paper's trajectories.
    pub trajectory: RawTrajectory,
    /// `[plant]`.
    pub plant: RawPlant,
    /// `[record]`.
    pub record: RawRecord,
    /// `[live]`.
    pub live: RawLive,
}

impl RawConfig {
    /// Parses TOML text; `origin` is kept for the errors of this and the validation stage.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let deserializer = toml::Deserializer::parse(text)
            .map_err(|err| ConfigError::syntax(origin, text, &err))?;
        let mut raw: RawConfig = serde_path_to_error::deserialize(deserializer)
            .map_err(|err| from_deserialize_error(origin, text, err))?;
        raw.origin = origin.to_owned();
        Ok(raw)
    }
}

/// `[robot]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields, expecting = "a [robot] table")]
pub struct RawRobot {
    /// The robot's name (iceoryx2 service prefix).
    pub name: String,
    /// The arm model.
    pub model: ArmModelKind,
    /// The URDF's controlled joints (absent: every movable joint); URDF arms only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub joints: Option<Vec<String>>,
    /// Positions [rad or m] of the URDF's movable joints left out of `joints` (absent ones: 0);
    /// URDF arms only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub held: Option<BTreeMap<String, f64>>,
    /// `[robot.two_link]`: what the controller's regressor knows of the two-link arm.
    pub two_link: RawTwoLinkNominal,
    /// `[robot.urdf]`: the controller's URDF, for `model = "urdf"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub urdf: Option<RawUrdfRobot>,
}

impl Default for RawRobot {
    fn default() -> Self {
        RawRobot {
            name: "paper-arm".to_owned(),
            model: ArmModelKind::TwoLink,
            joints: None,
            held: None,
            two_link: RawTwoLinkNominal::default(),
            urdf: None,
        }
    }
}

/// `[robot.urdf]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a [robot.urdf] table")]
pub struct RawUrdfRobot {
    /// The URDF file (relative to the config file's folder).
    pub file: String,
    /// [m/s^2] in the URDF's root frame.
    #[serde(default = "default_urdf_gravity")]
    pub gravity_m_s2: [f64; 3],
}

fn default_urdf_gravity() -> [f64; 3] {
    [0.0, 0.0, -9.81]
}

/// `[plant.urdf]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields, expecting = "a [plant.urdf] table")]
pub struct RawUrdfPlant {
    /// The plant's URDF (default: the controller's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// [m/s^2] (default: the controller's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gravity_m_s2: Option<[f64; 3]>,
    /// `[plant.urdf.payload]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub payload: Option<RawPayload>,
}

/// `[plant.urdf.payload]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a [plant.urdf.payload] table")]
pub struct RawPayload {
    /// The link it is fixed to.
    pub link: String,
    /// [kg].
    pub mass_kg: f64,
    /// [m] in the link's frame.
    #[serde(default)]
    pub com_m: [f64; 3],
    /// Principal moments about the centre of mass [kg m^2].
    #[serde(default)]
    pub inertia_kgm2: [f64; 3],
}

/// `controller.k_a`: per parameter, one value for all, or `{ normalized = RATE }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(
    untagged,
    expecting = "a list of numbers, one number or a table { normalized = RATE }"
)]
pub enum RawAdaptationGain {
    /// One value per parameter.
    Values(Vec<f64>),
    /// The same value for all.
    All(f64),
    /// Normalised by the regressor along the trajectory.
    Normalized(RawNormalizedGain),
}

/// `controller.k_a = { normalized = RATE }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawNormalizedGain {
    /// The adaptation rate [Nm/(rad/s) per s].
    pub normalized: f64,
}

/// `controller.theta_hat0`: values, or `"zero"` / `"nominal"` (the base parameters of the
/// controller's own URDF).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, expecting = "a list of numbers, \"zero\" or \"nominal\"")]
pub enum RawThetaHat0 {
    /// Explicit values.
    Values(Vec<f64>),
    /// `"zero"` or `"nominal"`.
    Named(String),
}

/// `[robot.two_link]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields, expecting = "a [robot.two_link] table")]
pub struct RawTwoLinkNominal {
    /// [m].
    pub l1_m: f64,
    /// [m/s^2].
    pub gravity_m_s2: f64,
}

impl Default for RawTwoLinkNominal {
    fn default() -> Self {
        RawTwoLinkNominal {
            l1_m: 0.4,
            gravity_m_s2: 9.81,
        }
    }
}

/// `[run]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields, expecting = "a [run] table")]
pub struct RawRun {
    /// Run length [s].
    pub duration_s: f64,
}

impl Default for RawRun {
    fn default() -> Self {
        RawRun { duration_s: 120.0 }
    }
}

/// `[loop]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields, expecting = "a [loop] table")]
pub struct RawLoop {
    /// Control rate [Hz].
    pub rate_hz: f64,
    /// Publish deadline inside the period [us].
    pub deadline_us: u64,
    /// Consecutive misses tolerated.
    pub max_consecutive_misses: u32,
    /// Busy-wait before each wake-up [us].
    pub spin_tail_us: u64,
    /// Cycles without a fresh state before stopping.
    pub state_timeout_cycles: u32,
    /// Status line interval [s].
    pub status_interval_s: f64,
}

impl Default for RawLoop {
    fn default() -> Self {
        RawLoop {
            rate_hz: 1000.0,
            deadline_us: 500,
            max_consecutive_misses: 80,
            spin_tail_us: 0,
            state_timeout_cycles: 50,
            status_interval_s: 1.0,
        }
    }
}

/// `[rt]` and `[plant.rt]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields, expecting = "an rt table")]
pub struct RawRt {
    /// Scheduling class.
    pub scheduler: Scheduler,
    /// `SCHED_FIFO` priority; absent means 80 for `[rt]` and 79 for `[plant.rt]`. Kept wide so
    /// that an out-of-range number gets the range in its error, not an integer-type message.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub priority: Option<i64>,
    /// Fail when the scheduler cannot be set.
    pub require_scheduler: bool,
    /// `mlockall` and stack pre-faulting.
    pub lock_memory: bool,
    /// Fail when memory cannot be locked.
    pub require_lock_memory: bool,
    /// CPU to pin to.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cpu: Option<usize>,
    /// Fail when the thread cannot be pinned.
    pub require_cpu: bool,
    /// Timer slack [ns]; 0 leaves the thread's default.
    pub timer_slack_ns: u64,
}

impl Default for RawRt {
    fn default() -> Self {
        RawRt {
            scheduler: Scheduler::Fifo,
            priority: None,
            require_scheduler: false,
            lock_memory: true,
            require_lock_memory: false,
            cpu: None,
            require_cpu: false,
            timer_slack_ns: 1,
        }
    }
}

/// `[controller]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields, expecting = "a [controller] table")]
pub struct RawController {
    /// Which law runs.
    pub kind: ControllerKind,
    /// Per joint [1/s].
    pub alpha: Vec<f64>,
    /// Per joint.
    pub k: Vec<f64>,
    /// Per joint.
    pub k_l: Vec<f64>,
    /// Per parameter, one value for all, or normalised.
    pub k_a: RawAdaptationGain,
    /// Forgetting factor.
    pub beta: f64,
    /// The learning memory's filter.
    pub learning_filter: LearningFilter,
    /// Waive condition (26).
    pub allow_unproven_gains: bool,
    /// Per joint [Nm]; absent: the two-link arm's [`TWO_LINK_TORQUE_LIMIT_NM`], a URDF arm's
    /// `<limit effort>`s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub torque_limit_nm: Option<Vec<f64>>,
    /// Per joint [rad].
    pub error_limit_rad: Vec<f64>,
    /// Per parameter, `"zero"` or `"nominal"`.
    pub theta_hat0: RawThetaHat0,
}

impl Default for RawController {
    fn default() -> Self {
        RawController {
            kind: ControllerKind::Hybrid,
            alpha: vec![3.0, 3.0],
            k: vec![3.0, 3.0],
            k_l: vec![2.9, 2.9],
            k_a: RawAdaptationGain::Values(vec![0.01; 5]),
            beta: 0.5,
            learning_filter: LearningFilter::ZeroPhase3,
            allow_unproven_gains: false,
            torque_limit_nm: None,
            error_limit_rad: vec![1.5, 1.5],
            theta_hat0: RawThetaHat0::Values(vec![0.0; 5]),
        }
    }
}

/// The paper's two-link arm: `|q|` limit [rad] of both joints (`safety.q_limit_rad`).
pub const TWO_LINK_Q_LIMIT_RAD: [f64; 2] = [3.5, 3.5];
/// The paper's two-link arm: `|qd|` limit [rad/s] of both joints (`safety.qd_limit_rad_s`).
pub const TWO_LINK_QD_LIMIT_RAD_S: [f64; 2] = [30.0, 30.0];
/// The paper's two-link arm: torque limit [Nm] of both joints (`controller.torque_limit_nm`,
/// `plant.torque_limit_nm`).
pub const TWO_LINK_TORQUE_LIMIT_NM: [f64; 2] = [50.0, 50.0];

/// `[safety]`. The limits absent take the two-link arm's constants above or a URDF arm's
/// `<limit>`s; the position limits are one of two forms, `q_limit_rad` (`[-l, l]`) or
/// `q_min_rad` with `q_max_rad`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields, expecting = "a [safety] table")]
pub struct RawSafety {
    /// Per joint [rad]: the interval `[-l, l]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_limit_rad: Option<Vec<f64>>,
    /// Per joint lower bound [rad] (`-inf`: none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_min_rad: Option<Vec<f64>>,
    /// Per joint upper bound [rad] (`inf`: none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub q_max_rad: Option<Vec<f64>>,
    /// Per joint [rad/s].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub qd_limit_rad_s: Option<Vec<f64>>,
    /// Start-up policy.
    pub startup: StartupPolicy,
    /// [rad].
    pub start_tolerance_rad: f64,
    /// [s].
    pub move_time_s: f64,
    /// Per joint [Nm/s].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub torque_rate_limit_nm_s: Option<Vec<f64>>,
    /// [s].
    pub saturation_limit_s: f64,
    /// Bound on `|theta_hat|`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub theta_norm_limit: Option<f64>,
    /// Accept online trajectory switches whose desired position jumps by more than
    /// `start_tolerance_rad`.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub allow_trajectory_jump: bool,
}

/// The default torque-rate limit of a joint, per Nm of its `controller.torque_limit_nm` [1/s]:
/// the full torque range in 10 ms.
pub const DEFAULT_TORQUE_RATE_PER_S: f64 = 100.0;

impl Default for RawSafety {
    fn default() -> Self {
        RawSafety {
            q_limit_rad: None,
            q_min_rad: None,
            q_max_rad: None,
            qd_limit_rad_s: None,
            startup: StartupPolicy::MoveToStart,
            start_tolerance_rad: 0.01,
            move_time_s: 2.0,
            torque_rate_limit_nm_s: None,
            saturation_limit_s: 0.5,
            theta_norm_limit: None,
            allow_trajectory_jump: false,
        }
    }
}

/// `[trajectory]`. When the table is present, `joint` is required.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a [trajectory] table")]
pub struct RawTrajectory {
    /// `[[trajectory.joint]]`, in joint order.
    pub joint: Vec<RawJoint>,
}

impl Default for RawTrajectory {
    /// The paper's trajectories: joint 1 `q_d1` (4 s) throughout; joint 2 `q_d2` (3 s), then
    /// `q_d3` (4 s) from 60 s.
    fn default() -> Self {
        let segment = |start_s, period_s, shape| RawSegment {
            start_s,
            period_s,
            shape,
            offset: None,
            cos: None,
            sin: None,
        };
        RawTrajectory {
            joint: vec![
                RawJoint {
                    name: "joint1".to_owned(),
                    segment: vec![segment(0.0, 4.0, RawShape::PaperQ1)],
                },
                RawJoint {
                    name: "joint2".to_owned(),
                    segment: vec![
                        segment(0.0, 3.0, RawShape::PaperQ2),
                        segment(60.0, 4.0, RawShape::PaperQ3),
                    ],
                },
            ],
        }
    }
}

/// `[[trajectory.joint]]`; both keys required.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a [[trajectory.joint]] table")]
pub struct RawJoint {
    /// The joint's name.
    pub name: String,
    /// `[[trajectory.joint.segment]]`, in time order.
    pub segment: Vec<RawSegment>,
}

/// The shape names of a segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RawShape {
    /// `paper-q1`.
    PaperQ1,
    /// `paper-q2`.
    PaperQ2,
    /// `paper-q3`.
    PaperQ3,
    /// `fourier` (with `offset`, `cos`, `sin`).
    Fourier,
}

/// `[[trajectory.joint.segment]]`; `start_s`, `period_s` and `shape` are required, the Fourier
/// coefficients belong to `shape = "fourier"` only (each defaults to zero / empty).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(
    deny_unknown_fields,
    expecting = "a [[trajectory.joint.segment]] table"
)]
pub struct RawSegment {
    /// [s].
    pub start_s: f64,
    /// [s].
    pub period_s: f64,
    /// The shape.
    pub shape: RawShape,
    /// Fourier constant term [rad].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<f64>,
    /// Fourier cosine coefficients [rad].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cos: Option<Vec<f64>>,
    /// Fourier sine coefficients [rad].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sin: Option<Vec<f64>>,
}

/// `[plant]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields, expecting = "a [plant] table")]
pub struct RawPlant {
    /// RK4 sub-steps per period.
    pub substeps: u32,
    /// Time source.
    pub clock: PlantClock,
    /// [rad].
    pub q0_rad: Vec<f64>,
    /// [rad/s].
    pub qd0_rad_s: Vec<f64>,
    /// [ms].
    pub watchdog_ms: u64,
    /// [Nm]; absent: the two-link arm's [`TWO_LINK_TORQUE_LIMIT_NM`], a URDF arm's
    /// `<limit effort>`s (of the plant's URDF).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub torque_limit_nm: Option<Vec<f64>>,
    /// `[plant.two_link]`: the simulated two-link arm's true parameters (sub-tables last: TOML
    /// writes them after plain keys).
    pub two_link: RawTwoLinkPlant,
    /// `[plant.urdf]`: the true URDF arm, for `robot.model = "urdf"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub urdf: Option<RawUrdfPlant>,
    /// `[plant.rt]`.
    pub rt: RawRt,
}

/// `[plant.two_link]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields, expecting = "a [plant.two_link] table")]
pub struct RawTwoLinkPlant {
    /// [kg].
    pub m_kg: Vec<f64>,
    /// [m].
    pub l_m: Vec<f64>,
    /// [m].
    pub lc_m: Vec<f64>,
    /// [kg m^2]; absent means thin rods.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inertia_kgm2: Option<Vec<f64>>,
    /// [m/s^2].
    pub gravity_m_s2: f64,
}

impl Default for RawTwoLinkPlant {
    fn default() -> Self {
        RawTwoLinkPlant {
            m_kg: vec![0.2, 0.2],
            l_m: vec![0.4, 0.4],
            lc_m: vec![0.2, 0.2],
            inertia_kgm2: None,
            gravity_m_s2: 9.81,
        }
    }
}

impl Default for RawPlant {
    fn default() -> Self {
        RawPlant {
            substeps: 1,
            clock: PlantClock::Lockstep,
            q0_rad: vec![0.0, 0.0],
            qd0_rad_s: vec![0.0, 0.0],
            watchdog_ms: 100,
            torque_limit_nm: None,
            two_link: RawTwoLinkPlant::default(),
            urdf: None,
            rt: RawRt::default(),
        }
    }
}

/// `[record]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields, expecting = "a [record] table")]
pub struct RawRecord {
    /// Whether runs are recorded.
    pub enabled: bool,
    /// Log directory.
    pub dir: String,
    /// [ms].
    pub chunk_ms: u64,
    /// [s].
    pub sync_interval_s: f64,
    /// Ring capacity in records.
    pub ring_capacity: usize,
    /// [s].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rotate_s: Option<f64>,
    /// [MB].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rotate_mb: Option<u64>,
    /// Group that may read the logs (default: the owner only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub group: Option<String>,
}

impl Default for RawRecord {
    fn default() -> Self {
        RawRecord {
            enabled: true,
            dir: "runs".to_owned(),
            chunk_ms: 100,
            sync_interval_s: 2.0,
            ring_capacity: 8192,
            rotate_s: None,
            rotate_mb: None,
            group: None,
        }
    }
}

/// `[live]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields, expecting = "a [live] table")]
pub struct RawLive {
    /// Whether the processes serve the live view.
    pub enabled: bool,
    /// The controller's address (`IP:port`).
    pub address: String,
    /// The plant's address; default: the controller's port + 1.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plant_address: Option<String>,
    /// Whether a non-loopback address may be bound.
    pub allow_remote: bool,
    /// Messages each client's queue holds.
    pub queue_len: usize,
    /// Per topic: at most this many messages per second [Hz].
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub max_rate_hz: BTreeMap<String, f64>,
}

impl Default for RawLive {
    fn default() -> Self {
        RawLive {
            enabled: false,
            address: "127.0.0.1:8765".to_owned(),
            plant_address: None,
            allow_remote: false,
            queue_len: 4096,
            max_rate_hz: BTreeMap::new(),
        }
    }
}

impl From<&RtConfig> for RawRt {
    fn from(rt: &RtConfig) -> Self {
        RawRt {
            scheduler: rt.scheduler,
            priority: Some(i64::from(rt.priority)),
            require_scheduler: rt.require_scheduler,
            lock_memory: rt.lock_memory,
            require_lock_memory: rt.require_lock_memory,
            cpu: rt.cpu,
            require_cpu: rt.require_cpu,
            timer_slack_ns: rt.timer_slack_ns.unwrap_or(0),
        }
    }
}

impl From<&SegmentSpec> for RawSegment {
    fn from(segment: &SegmentSpec) -> Self {
        let (shape, offset, cos, sin) = match &segment.shape {
            ShapeSpec::PaperQ1 => (RawShape::PaperQ1, None, None, None),
            ShapeSpec::PaperQ2 => (RawShape::PaperQ2, None, None, None),
            ShapeSpec::PaperQ3 => (RawShape::PaperQ3, None, None, None),
            ShapeSpec::Fourier { offset, cos, sin } => (
                RawShape::Fourier,
                Some(*offset),
                Some(cos.clone()),
                Some(sin.clone()),
            ),
        };
        RawSegment {
            start_s: segment.start_s,
            period_s: segment.period_s,
            shape,
            offset,
            cos,
            sin,
        }
    }
}

impl From<&Config> for RawConfig {
    /// Every resolved value written explicitly (the inertia and the priorities included); the
    /// position limits as `q_limit_rad` when every joint's interval is a finite `[-l, l]`.
    fn from(c: &Config) -> Self {
        let s = &c.safety;
        let symmetric = s
            .q_min_rad
            .iter()
            .zip(&s.q_max_rad)
            .all(|(lo, hi)| hi.is_finite() && *lo == -*hi);
        RawConfig {
            origin: String::new(),
            base_dir: None,
            // The texts the config was resolved with, not the files as they are now.
            urdf_source: UrdfSource::of(c.urdf_files()),
            robot: RawRobot {
                name: c.robot.name.clone(),
                model: c.robot.model,
                joints: c
                    .robot
                    .urdf
                    .as_ref()
                    .and_then(|u| u.selection.joints.clone()),
                held: c
                    .robot
                    .urdf
                    .as_ref()
                    .filter(|u| !u.selection.held.is_empty())
                    .map(|u| u.selection.held.iter().cloned().collect()),
                two_link: RawTwoLinkNominal {
                    l1_m: c.robot.two_link.l1_m,
                    gravity_m_s2: c.robot.two_link.gravity_m_s2,
                },
                urdf: c.robot.urdf.as_ref().map(|u| RawUrdfRobot {
                    file: u.file.path().display().to_string(),
                    gravity_m_s2: u.gravity_m_s2,
                }),
            },
            run: RawRun {
                duration_s: c.run.duration_s,
            },
            control_loop: RawLoop {
                rate_hz: c.control_loop.rate_hz,
                deadline_us: c.control_loop.deadline_us,
                max_consecutive_misses: c.control_loop.max_consecutive_misses,
                spin_tail_us: c.control_loop.spin_tail_us,
                state_timeout_cycles: c.control_loop.state_timeout_cycles,
                status_interval_s: c.control_loop.status_interval_s,
            },
            rt: RawRt::from(&c.rt),
            controller: RawController {
                kind: c.controller.kind,
                alpha: c.controller.alpha.to_vec(),
                k: c.controller.k.to_vec(),
                k_l: c.controller.k_l.to_vec(),
                k_a: match &c.controller.k_a {
                    AdaptationGain::PerParameter(v) => RawAdaptationGain::Values(v.clone()),
                    AdaptationGain::Normalized { rate } => {
                        RawAdaptationGain::Normalized(RawNormalizedGain { normalized: *rate })
                    }
                },
                beta: c.controller.beta,
                learning_filter: c.controller.learning_filter,
                allow_unproven_gains: c.controller.allow_unproven_gains,
                torque_limit_nm: Some(c.controller.torque_limit_nm.to_vec()),
                error_limit_rad: c.controller.error_limit_rad.to_vec(),
                theta_hat0: RawThetaHat0::Values(c.controller.theta_hat0.to_vec()),
            },
            safety: RawSafety {
                q_limit_rad: symmetric.then(|| s.q_max_rad.clone()),
                q_min_rad: (!symmetric).then(|| s.q_min_rad.clone()),
                q_max_rad: (!symmetric).then(|| s.q_max_rad.clone()),
                qd_limit_rad_s: Some(s.qd_limit_rad_s.clone()),
                startup: c.safety.startup,
                start_tolerance_rad: c.safety.start_tolerance_rad,
                move_time_s: c.safety.move_time_s,
                torque_rate_limit_nm_s: Some(c.safety.torque_rate_limit_nm_s.clone()),
                saturation_limit_s: c.safety.saturation_limit_s,
                theta_norm_limit: c.safety.theta_norm_limit,
                allow_trajectory_jump: c.safety.allow_trajectory_jump,
            },
            trajectory: RawTrajectory {
                joint: c
                    .trajectory
                    .joints
                    .iter()
                    .map(|joint| RawJoint {
                        name: joint.name.clone(),
                        segment: joint.segments.iter().map(RawSegment::from).collect(),
                    })
                    .collect(),
            },
            plant: RawPlant {
                substeps: c.plant.substeps,
                clock: c.plant.clock,
                q0_rad: c.plant.q0_rad.to_vec(),
                qd0_rad_s: c.plant.qd0_rad_s.to_vec(),
                watchdog_ms: c.plant.watchdog_ms,
                torque_limit_nm: Some(c.plant.torque_limit_nm.to_vec()),
                two_link: RawTwoLinkPlant {
                    m_kg: c.plant.two_link.m_kg.to_vec(),
                    l_m: c.plant.two_link.l_m.to_vec(),
                    lc_m: c.plant.two_link.lc_m.to_vec(),
                    inertia_kgm2: Some(c.plant.two_link.inertia_kgm2.to_vec()),
                    gravity_m_s2: c.plant.two_link.gravity_m_s2,
                },
                urdf: c.plant.urdf.as_ref().map(|u| RawUrdfPlant {
                    file: Some(u.file.path().display().to_string()),
                    gravity_m_s2: Some(u.gravity_m_s2),
                    payload: u.payload.as_ref().map(|p| RawPayload {
                        link: p.link.clone(),
                        mass_kg: p.mass_kg,
                        com_m: p.com_m,
                        inertia_kgm2: p.inertia_kgm2,
                    }),
                }),
                rt: RawRt::from(&c.plant.rt),
            },
            record: RawRecord {
                enabled: c.record.enabled,
                dir: c.record.dir.display().to_string(),
                chunk_ms: c.record.chunk_ms,
                sync_interval_s: c.record.sync_interval_s,
                ring_capacity: c.record.ring_capacity,
                rotate_s: c.record.rotate_s,
                rotate_mb: c.record.rotate_mb,
                group: c.record.group.clone(),
            },
            live: RawLive {
                enabled: c.live.enabled,
                address: c.live.address.to_string(),
                plant_address: c.live.plant_address.map(|a| a.to_string()),
                allow_remote: c.live.allow_remote,
                queue_len: c.live.queue_len,
                max_rate_hz: c.live.max_rate_hz.clone(),
            },
        }
    }
}
