//! The configuration: the TOML schema, its validation, and the validated [`Config`] the rest of
//! halc reads.
//!
//! Two stages, as in ripgrep: [`raw::RawConfig`] is exactly what the file says (serde, every table
//! `deny_unknown_fields`, missing keys take the paper's values), and [`Config`] is what survived
//! validation (`TryFrom<RawConfig>`): fixed-size per-joint arrays, resolved defaults, the shared
//! enums. Nothing else in halc looks at the raw form.
//!
//! Every failure is one [`ConfigError`], displayed as one line naming the origin (the file), the
//! dotted key path (0-based indices, e.g. `trajectory.joint[1].segment[0].period_s`), the reason
//! and the offending value: `config/paper.toml: controller.beta: must be in (0, 1), got 1.5`.
//! Validation stops at the first error.
//!
//! The defaults are the paper's experiment; `config/paper.toml` spells them out with comments and
//! [`Config::paper_default`] is the same configuration built in.

mod arm;
pub use arm::PlantArmError;
pub mod bounds;
mod edit;
pub use edit::{ConfigEdit, ConfigEditError};
mod error;
pub mod raw;
mod urdf_source;
mod validate;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::control::{ControllerKind, LearningFilter};
use crate::model::urdf::UrdfOptions;
use crate::trajectory::SegmentSpec;

pub use error::ConfigError;
use raw::RawConfig;
pub use urdf_source::{UrdfFile, UrdfSource};

/// The origin named in errors about the built-in default configuration.
pub const BUILT_IN_ORIGIN: &str = "<built-in paper default>";

/// The origin named in errors caused by command-line overrides.
pub const COMMAND_LINE_ORIGIN: &str = "command line";

/// The arm model the controller's regressor (and the simulated plant) use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ArmModelKind {
    /// The planar two-link revolute arm in a vertical plane (2 joints, 5 parameters).
    TwoLink,
    /// Any serial arm from a URDF (`[robot.urdf]`): its movable joints, its base parameters.
    Urdf,
}

/// The Linux scheduling class requested for a real-time thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scheduler {
    /// `SCHED_FIFO` at the configured priority.
    Fifo,
    /// `SCHED_OTHER` (the normal time-sharing class; the priority is not used).
    Other,
}

/// What the controller does when activated while the arm is not at the trajectory's start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StartupPolicy {
    /// Refuse to start, naming the joint and its distance from `q_d(0)`.
    Refuse,
    /// Move smoothly to `q_d(0)` under PD first (over `move_time_s`), then start the law.
    MoveToStart,
}

/// How the simulated plant's time advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlantClock {
    /// One integration step per received command: bit-identical to the in-process sim.
    Lockstep,
    /// Free-running on the wall clock at the control rate, as a real drive would.
    Realtime,
}

/// A validated halc configuration: everything a run needs, already checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// `[robot]`: the robot's identity.
    pub robot: RobotConfig,
    /// `[run]`: how long a run lasts.
    pub run: RunConfig,
    /// `[loop]`: the periodic control loop's timing.
    pub control_loop: LoopConfig,
    /// `[rt]`: real-time set-up of the controller's loop thread.
    pub rt: RtConfig,
    /// `[controller]`: the control law and its gains.
    pub controller: ControllerConfig,
    /// `[safety]`: state limits and start-up behaviour.
    pub safety: SafetyConfig,
    /// `[trajectory]`: the desired trajectory, per joint.
    pub trajectory: TrajectoryConfig,
    /// `[plant]`: the simulated arm (the true parameters) and its drive.
    pub plant: PlantConfig,
    /// `[record]`: the MCAP recording.
    pub record: RecordConfig,
    /// `[live]`: the live view (Foxglove WebSocket server).
    pub live: LiveConfig,
}

/// `[robot]`.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotConfig {
    /// 1 to 32 characters of `[A-Za-z0-9_-]`; the iceoryx2 services are `halc/<name>/...`.
    pub name: String,
    /// The arm model.
    pub model: ArmModelKind,
    /// `[robot.two_link]`: what the controller knows of the two-link arm.
    pub two_link: TwoLinkNominal,
    /// `[robot.urdf]`: the controller's URDF (its nominal model), when `model = "urdf"`.
    pub urdf: Option<UrdfRobotConfig>,
    /// Joints of the arm (resolved from the model).
    pub dof: usize,
    /// Parameters the controller estimates (resolved from the model: 5 for the two-link arm,
    /// the base-parameter count of a URDF arm).
    pub parameter_count: usize,
}

/// `[robot.urdf]` with `[robot] joints` and `held`.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfRobotConfig {
    /// The URDF file, resolved (relative paths from the config file's folder), and its text.
    pub file: UrdfFile,
    /// Gravity in the URDF's root frame [m/s^2].
    pub gravity_m_s2: [f64; 3],
    /// `[robot] joints` and `held`: the controlled joints and the held positions of the others,
    /// as given (the plant's URDF is loaded with the same).
    pub selection: UrdfOptions,
}

/// `[plant.urdf]`: the simulated arm's truth when `model = "urdf"`.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfPlantConfig {
    /// The plant's URDF (default: the controller's), resolved, and its text.
    pub file: UrdfFile,
    /// Gravity [m/s^2] (default: the controller's).
    pub gravity_m_s2: [f64; 3],
    /// The controller's `[robot] joints` and `held` (the plant is the same arm).
    pub selection: UrdfOptions,
    /// A payload only the plant knows.
    pub payload: Option<PayloadConfig>,
}

/// `[plant.urdf.payload]`: a rigid body fixed to a link.
#[derive(Debug, Clone, PartialEq)]
pub struct PayloadConfig {
    /// The link it is fixed to.
    pub link: String,
    /// Mass [kg]; > 0.
    pub mass_kg: f64,
    /// Centre of mass in the link's frame [m].
    pub com_m: [f64; 3],
    /// Principal moments about the centre of mass, along the link's axes [kg m^2].
    pub inertia_kgm2: [f64; 3],
}

/// `[robot.two_link]`: the two-link arm as its controller knows it (the regressor's inputs).
#[derive(Debug, Clone, PartialEq)]
pub struct TwoLinkNominal {
    /// Link-1 length known to the regressor [m]; > 0.
    pub l1_m: f64,
    /// Gravity known to the regressor [m/s^2], along -Y; >= 0.
    pub gravity_m_s2: f64,
}

/// `[plant.two_link]`: the simulated two-link arm's true parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct TwoLinkPlant {
    /// Link masses [kg]; > 0.
    pub m_kg: [f64; 2],
    /// Link lengths [m]; > 0.
    pub l_m: [f64; 2],
    /// Distances from each joint to its link's centre of mass [m]; > 0.
    pub lc_m: [f64; 2],
    /// Link inertias about their centres of mass [kg m^2]; > 0. Resolved: when the key is absent,
    /// thin rods `m l^2 / 12`.
    pub inertia_kgm2: [f64; 2],
    /// Gravity [m/s^2], along -Y; >= 0.
    pub gravity_m_s2: f64,
}

/// `[run]`.
#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// Run length [s]; finite and > 0.
    pub duration_s: f64,
}

/// `[loop]`.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopConfig {
    /// Control rate [Hz]; `1e9 / rate_hz` is a whole number of nanoseconds.
    pub rate_hz: f64,
    /// Control period [ns], derived from `rate_hz` (not a key of its own).
    pub period_ns: u64,
    /// Budget inside the period by which the torque must be published [us]; `< period`.
    pub deadline_us: u64,
    /// Consecutive deadline misses tolerated before the loop faults; >= 1.
    pub max_consecutive_misses: u32,
    /// Busy-wait before each wake-up instead of sleeping [us]; `< period` (0 = never spin).
    pub spin_tail_us: u64,
    /// Cycles without a fresh plant state before the controller stops; >= 1.
    pub state_timeout_cycles: u32,
    /// Interval between status lines of a running loop [s]; > 0.
    pub status_interval_s: f64,
}

impl LoopConfig {
    /// The control period `dt` [s], the nearest double to `period_ns / 1e9`.
    pub fn period_s(&self) -> f64 {
        self.period_ns as f64 / 1e9
    }

    /// The publish deadline inside the period [ns].
    pub fn deadline_ns(&self) -> u64 {
        self.deadline_us * 1_000
    }
}

/// `[rt]` and `[plant.rt]`: real-time set-up of one loop thread.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtConfig {
    /// Scheduling class.
    pub scheduler: Scheduler,
    /// `SCHED_FIFO` priority, 1..=99 (ignored for [`Scheduler::Other`]).
    pub priority: u8,
    /// Fail (instead of warning and continuing) when the scheduler cannot be set.
    pub require_scheduler: bool,
    /// Lock current and future memory (`mlockall`) and pre-fault the stack.
    pub lock_memory: bool,
    /// Fail when memory cannot be locked.
    pub require_lock_memory: bool,
    /// Pin the thread to this CPU; `None` leaves the affinity alone.
    pub cpu: Option<usize>,
    /// Fail when the thread cannot be pinned.
    pub require_cpu: bool,
    /// Timer slack [ns] set with `PR_SET_TIMERSLACK`; `None` (key `timer_slack_ns = 0`) leaves
    /// the thread's default slack unchanged. Default `Some(1)`.
    pub timer_slack_ns: Option<u64>,
}

/// `controller.k_a`: the diagonal adaptation gain.
#[derive(Debug, Clone, PartialEq)]
pub enum AdaptationGain {
    /// One gain per parameter; each > 0.
    PerParameter(Vec<f64>),
    /// `{ normalized = RATE }`: per-parameter gains from the regressor along the trajectory
    /// ([`crate::control::normalized_adaptation_gains`]); `rate` > 0 [Nm/(rad/s) per s].
    Normalized {
        /// The adaptation rate.
        rate: f64,
    },
}

/// `[controller]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    /// Which law runs.
    pub kind: ControllerKind,
    /// `alpha` of `s = dq_dot + alpha dq`, per joint [1/s]; > 0.
    pub alpha: Vec<f64>,
    /// PD gain `K` of `U_pd = -K s`, per joint [Nm s/rad]; > 0.
    pub k: Vec<f64>,
    /// Learning gain `K_l`, per joint [Nm s/rad]; > 0.
    pub k_l: Vec<f64>,
    /// Adaptation gain `K_a` (diagonal).
    pub k_a: AdaptationGain,
    /// Forgetting factor `beta` of the learning law; in (0, 1).
    pub beta: f64,
    /// The filter `Q` on the learning memory.
    pub learning_filter: LearningFilter,
    /// Run gains that violate the paper's sufficient condition (26) `K - K_l/(2 beta) > 0`.
    pub allow_unproven_gains: bool,
    /// Torque saturation, per joint [Nm]; > 0 (default: a URDF's `<limit effort>`).
    pub torque_limit_nm: Vec<f64>,
    /// Tracking-error limit that stops the run with a fault, per joint [rad]; > 0.
    pub error_limit_rad: Vec<f64>,
    /// Initial parameter estimate `theta_hat(0)`; finite.
    pub theta_hat0: Vec<f64>,
}

/// `[safety]`.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyConfig {
    /// `q` below this stops the controller, per joint [rad]; `-inf`: no lower bound. Resolved
    /// from `q_limit_rad` (`-l`), `q_min_rad`, or a URDF's `<limit lower>`.
    pub q_min_rad: Vec<f64>,
    /// `q` above this stops the controller, per joint [rad]; `inf`: no upper bound;
    /// `q_min_rad < q_max_rad`. Resolved from `q_limit_rad` (`l`), `q_max_rad`, or a URDF's
    /// `<limit upper>`.
    pub q_max_rad: Vec<f64>,
    /// `|qd|` above this stops the controller, per joint [rad/s]; > 0.
    pub qd_limit_rad_s: Vec<f64>,
    /// What to do when the arm is not at `q_d(0)` on activation.
    pub startup: StartupPolicy,
    /// Distance from `q_d(0)` counted as "at the start", every joint [rad]; > 0.
    pub start_tolerance_rad: f64,
    /// Duration of the move to the start [s]; > 0.
    pub move_time_s: f64,
    /// The commanded torque may change by at most this per second, per joint [Nm/s]; > 0.
    /// Default: 100 times the joint's `controller.torque_limit_nm` per second.
    pub torque_rate_limit_nm_s: Vec<f64>,
    /// A joint's command may stay clamped at its torque limit at most this long [s]; > 0.
    pub saturation_limit_s: f64,
    /// `|theta_hat|` (Euclidean) above this stops the controller; `None`: no bound.
    pub theta_norm_limit: Option<f64>,
    /// Accept an online trajectory switch whose desired position jumps by more than
    /// `start_tolerance_rad` at the switch (default: refused; see docs/contract.md).
    pub allow_trajectory_jump: bool,
}

/// `[trajectory]`: one entry per joint, in joint order.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryConfig {
    /// The joints' trajectories.
    pub joints: Vec<JointTrajectory>,
}

impl TrajectoryConfig {
    /// The segments of every joint, in joint order (what `Trajectory::new` takes).
    pub fn segments(&self) -> Vec<Vec<SegmentSpec>> {
        self.joints
            .iter()
            .map(|joint| joint.segments.clone())
            .collect()
    }

    /// The joint names, in joint order.
    pub fn joint_names(&self) -> Vec<&str> {
        self.joints
            .iter()
            .map(|joint| joint.name.as_str())
            .collect()
    }
}

/// `[[trajectory.joint]]`: one joint's sequence of periodic segments.
#[derive(Debug, Clone, PartialEq)]
pub struct JointTrajectory {
    /// The joint's name (unique, non-empty), used in reports and logs.
    pub name: String,
    /// Non-empty; the first starts at 0 s, starts strictly increase, every start and period is a
    /// whole number of control periods, and the paper's shapes have their own periods (4, 3, 4 s).
    pub segments: Vec<SegmentSpec>,
}

/// `[plant]`: the simulated arm (its true parameters under the model's own table) and its drive.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantConfig {
    /// `[plant.two_link]`: the true two-link arm.
    pub two_link: TwoLinkPlant,
    /// `[plant.urdf]`: the true URDF arm, when `robot.model = "urdf"`.
    pub urdf: Option<UrdfPlantConfig>,
    /// RK4 sub-steps per control period; >= 1.
    pub substeps: u32,
    /// How the plant's time advances.
    pub clock: PlantClock,
    /// Initial joint angles [rad]; finite.
    pub q0_rad: Vec<f64>,
    /// Initial joint velocities [rad/s]; finite.
    pub qd0_rad_s: Vec<f64>,
    /// No fresh command for this long means safe torque off [ms]; >= 1.
    pub watchdog_ms: u64,
    /// Commands beyond these are clamped and flagged, per joint [Nm]; > 0 (default: the plant's
    /// URDF's `<limit effort>`).
    pub torque_limit_nm: Vec<f64>,
    /// Real-time set-up of the plant's loop thread.
    pub rt: RtConfig,
}

/// `[record]`.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordConfig {
    /// Whether runs are recorded.
    pub enabled: bool,
    /// Directory of the MCAP files (relative paths are relative to the current directory).
    pub dir: PathBuf,
    /// MCAP chunk length [ms]; >= 1.
    pub chunk_ms: u64,
    /// Interval between `fsync`s of the log [s]; > 0.
    pub sync_interval_s: f64,
    /// Records the wait-free ring holds; >= 1.
    pub ring_capacity: usize,
    /// Start a new file after this long [s]; > 0 when set.
    pub rotate_s: Option<f64>,
    /// Start a new file after this size [MB]; >= 1 when set.
    pub rotate_mb: Option<u64>,
    /// The group that may read the logs and the resolved config (files `0640`, created
    /// directories `0750`); `None` (the default): the owner only (`0600` / `0700`). Resolved
    /// when the files are created, so a log replayed on another host does not need it.
    pub group: Option<String>,
}

/// `[live]`: the Foxglove WebSocket live view of `halc run` / `launch` and `plant-sim`
/// (`crate::live`). The protocol has no authentication: anyone who reaches the port sees the run.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveConfig {
    /// Whether the processes serve it (also `--live`).
    pub enabled: bool,
    /// The controller's address; loopback unless `allow_remote`; port below 65535 (port 0:
    /// any free port).
    pub address: std::net::SocketAddr,
    /// The plant's address, if given; see [`LiveConfig::plant_address`].
    pub plant_address: Option<std::net::SocketAddr>,
    /// Whether a non-loopback address may be bound (the protocol has no authentication).
    pub allow_remote: bool,
    /// Messages each client's queue holds before it drops its oldest [messages]; >= 1.
    pub queue_len: usize,
    /// Per topic (a topic of the logs): at most this many messages per second [Hz]; > 0.
    pub max_rate_hz: std::collections::BTreeMap<String, f64>,
}

impl LiveConfig {
    /// The plant's address: `plant_address`, else the controller's with the port + 1 (port 0
    /// stays 0: any free port).
    pub fn plant_address(&self) -> std::net::SocketAddr {
        self.plant_address.unwrap_or_else(|| {
            let mut a = self.address;
            if a.port() != 0 {
                a.set_port(a.port().saturating_add(1));
            }
            a
        })
    }
}

/// Values given on the command line that replace the file's.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Overrides {
    /// Replaces `controller.kind`.
    pub controller: Option<ControllerKind>,
    /// Replaces `run.duration_s` [s].
    pub duration_s: Option<f64>,
}

impl Config {
    /// Joints of the configured arm.
    pub fn dof(&self) -> usize {
        self.robot.dof
    }

    /// Reads, parses and validates the TOML file at `path`; errors name the path as given.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|io| ConfigError::Read {
            origin: origin.clone(),
            io,
        })?;
        let mut raw = RawConfig::parse(&text, &origin)?;
        raw.base_dir = path.parent().map(Path::to_path_buf);
        Config::try_from(raw)
    }

    /// Parses and validates TOML text; `origin` (usually the file name) is named in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        Config::try_from(RawConfig::parse(text, origin)?)
    }

    /// [`Config::from_toml_str`] of a stored config (a log's), its URDF files read from `urdfs`
    /// (see [`UrdfSource::Stored`]); a copy that cannot be used is a
    /// [`ConfigError::StoredUrdf`].
    pub fn from_stored_toml(
        text: &str,
        origin: &str,
        urdfs: UrdfSource,
    ) -> Result<Self, ConfigError> {
        let mut raw = RawConfig::parse(text, origin)?;
        raw.urdf_source = urdfs;
        Config::try_from(raw)
    }

    /// The URDF files the config read (the controller's, then the plant's if it is another
    /// file), each once.
    pub fn urdf_files(&self) -> Vec<&UrdfFile> {
        let mut files: Vec<&UrdfFile> = Vec::new();
        let robot = self.robot.urdf.iter().map(|u| &u.file);
        let plant = self.plant.urdf.iter().map(|u| &u.file);
        for file in robot.chain(plant) {
            if files.iter().all(|f| f.path() != file.path()) {
                files.push(file);
            }
        }
        files
    }

    /// The paper's experiment (identical to `config/paper.toml`).
    pub fn paper_default() -> Self {
        let raw = RawConfig {
            origin: BUILT_IN_ORIGIN.to_owned(),
            ..RawConfig::default()
        };
        // The raw defaults are the paper's values; a unit test validates them.
        Config::try_from(raw).expect("the built-in paper default is a valid config")
    }

    /// The resolved configuration as TOML (every key explicit), for logs and `halc check-config`.
    /// Loading the text again gives an equal `Config`.
    pub fn to_toml_string(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(&RawConfig::from(self))
    }

    /// This config with the live view on (`--live [ADDR]`): `ADDR` replaces `live.address`,
    /// or for `plant` (plant-sim's `--live`) `live.plant_address`; validated again, so an
    /// address refused in the file is refused here too (errors name [`COMMAND_LINE_ORIGIN`]
    /// and the key).
    pub fn with_live(self, address: Option<&str>, plant: bool) -> Result<Self, ConfigError> {
        let mut raw = RawConfig::from(&self);
        raw.origin = COMMAND_LINE_ORIGIN.to_owned();
        raw.live.enabled = true;
        match (address, plant) {
            (Some(a), false) => a.clone_into(&mut raw.live.address),
            (Some(a), true) => raw.live.plant_address = Some(a.to_owned()),
            (None, _) => {}
        }
        Config::try_from(raw)
    }

    /// This config with values given on the command line; errors name
    /// [`COMMAND_LINE_ORIGIN`] and the overridden key.
    pub fn with_overrides(self, overrides: &Overrides) -> Result<Self, ConfigError> {
        if *overrides == Overrides::default() {
            return Ok(self);
        }
        let mut raw = RawConfig::from(&self);
        raw.origin = COMMAND_LINE_ORIGIN.to_owned();
        if let Some(kind) = overrides.controller {
            raw.controller.kind = kind;
        }
        if let Some(duration_s) = overrides.duration_s {
            raw.run.duration_s = duration_s;
        }
        Config::try_from(raw)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::ShapeSpec;

    fn repo_file(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join(name)
    }

    fn paper_text() -> String {
        std::fs::read_to_string(repo_file("config/paper.toml")).expect("config/paper.toml")
    }

    fn error_line(text: &str) -> String {
        Config::from_toml_str(text, "t.toml")
            .expect_err("the config must be rejected")
            .to_string()
    }

    #[test]
    fn paper_default_equals_parsing_config_paper_toml() {
        let loaded = Config::load(&repo_file("config/paper.toml")).expect("paper.toml is valid");
        assert_eq!(loaded, Config::paper_default());
    }

    #[test]
    fn the_config_accepts_exactly_the_robot_names_the_contract_accepts() {
        let limit = crate::contract::MAX_ROBOT_NAME_LEN;
        for len in [1, limit, limit + 1] {
            let name = "r".repeat(len);
            let config = Config::from_toml_str(&format!("[robot]\nname = \"{name}\"\n"), "t.toml");
            let contract = crate::contract::service_names(&name);
            assert_eq!(config.is_ok(), contract.is_ok(), "{len} characters");
        }
    }

    #[test]
    fn a_record_group_that_is_not_a_group_name_is_rejected() {
        for bad in ["", "-x", "a b", "a/b"] {
            let text = format!("[record]\ngroup = \"{bad}\"\n");
            assert!(error_line(&text).contains("record.group"), "{bad:?}");
        }
        let ok = Config::from_toml_str("[record]\ngroup = \"robotics\"\n", "t.toml").unwrap();
        assert_eq!(ok.record.group.as_deref(), Some("robotics"));
    }

    #[test]
    fn an_empty_document_is_the_paper_default() {
        assert_eq!(
            Config::from_toml_str("", "empty.toml").unwrap(),
            Config::paper_default()
        );
    }

    #[test]
    fn paper_default_has_the_papers_numbers() {
        let c = Config::paper_default();
        assert_eq!(c.control_loop.period_ns, 1_000_000);
        assert_eq!(c.control_loop.period_s(), 0.001);
        assert_eq!(c.controller.kind, ControllerKind::Hybrid);
        assert_eq!(c.controller.learning_filter, LearningFilter::ZeroPhase3);
        assert_eq!(c.controller.k_l, [2.9, 2.9]);
        assert_eq!(c.trajectory.joint_names(), ["joint1", "joint2"]);
        let [j1, j2] = &c.trajectory.segments()[..] else {
            panic!("two joints")
        };
        assert_eq!(j1.len(), 1);
        assert_eq!(j1[0].shape, ShapeSpec::PaperQ1);
        assert_eq!(j2.len(), 2);
        assert_eq!((j2[1].start_s, j2[1].period_s), (60.0, 4.0));
        assert_eq!(j2[1].shape, ShapeSpec::PaperQ3);
        let thin_rod = 0.2 * 0.4 * 0.4 / 12.0;
        assert_eq!(c.plant.two_link.inertia_kgm2, [thin_rod, thin_rod]);
        assert_eq!(c.rt.priority, 80);
        assert_eq!(c.plant.rt.priority, 79);
        assert_eq!(c.rt.timer_slack_ns, Some(1));
    }

    #[test]
    fn paper_unfiltered_differs_from_paper_only_in_the_learning_filter() {
        let unfiltered = Config::load(&repo_file("config/paper-unfiltered.toml")).unwrap();
        let mut expected = Config::paper_default();
        expected.controller.learning_filter = LearningFilter::None;
        assert_eq!(unfiltered, expected);
    }

    #[test]
    fn the_paper_default_round_trips_through_toml() {
        let paper = Config::paper_default();
        let text = paper.to_toml_string().unwrap();
        assert_eq!(
            Config::from_toml_str(&text, "resolved.toml").unwrap(),
            paper
        );
    }

    #[test]
    fn a_config_with_every_optional_key_set_round_trips_through_toml() {
        let text = paper_text()
            + r#"
rotate_s = 30.0
rotate_mb = 64
"#;
        let text = text
            .replace("# cpu = 1\n", "cpu = 1\n")
            .replace("timer_slack_ns = 1", "timer_slack_ns = 0")
            .replace("# inertia_kgm2 = ", "inertia_kgm2 = ")
            .replace("# plant_address = ", "plant_address = ")
            .replace("# max_rate_hz = ", "max_rate_hz = ")
            .replace(
                "period_s = 4.0\nshape = \"paper-q1\"",
                "period_s = 2.5\nshape = \"fourier\"\noffset = 0.1\ncos = [0.2, -0.05]\nsin = [0.3]",
            );
        let config = Config::from_toml_str(&text, "all.toml").unwrap();
        assert_eq!(config.rt.cpu, Some(1));
        assert_eq!(config.rt.timer_slack_ns, None);
        assert_eq!(config.record.rotate_mb, Some(64));
        assert_eq!(
            config.live.plant_address,
            Some("127.0.0.1:8766".parse().unwrap())
        );
        assert_eq!(config.live.max_rate_hz.len(), 2);
        assert_eq!(
            config.trajectory.joints[0].segments[0].shape,
            ShapeSpec::Fourier {
                offset: 0.1,
                cos: vec![0.2, -0.05],
                sin: vec![0.3]
            }
        );
        let again = Config::from_toml_str(&config.to_toml_string().unwrap(), "again.toml");
        assert_eq!(again.unwrap(), config);
    }

    #[test]
    fn an_error_is_one_line_with_origin_key_reason_and_value() {
        let text = paper_text().replace("beta = 0.5", "beta = 1.5");
        assert_eq!(
            error_line(&text),
            "t.toml: controller.beta: must be in (0, 1), got 1.5"
        );
    }

    #[test]
    fn a_serde_error_names_the_line_of_the_offending_value() {
        let err = error_line("[run]\n\nduration_s = \"long\"\n");
        assert!(
            err.starts_with("t.toml:3: run.duration_s: wrong type: "),
            "{err}"
        );
    }

    #[test]
    fn condition_26_names_the_joint_and_the_numbers() {
        let text = paper_text().replace("k_l = [2.9, 2.9]", "k_l = [2.9, 3.2]");
        let err = error_line(&text);
        assert!(err.contains("controller.k_l[1]"), "{err}");
        assert!(err.contains("joint2"), "{err}");
        assert!(err.contains("3 - 3.2/(2*0.5) = -0.2"), "{err}");
    }

    #[test]
    fn condition_26_is_waived_by_allow_unproven_gains() {
        let text = paper_text()
            .replace("k_l = [2.9, 2.9]", "k_l = [2.9, 3.2]")
            .replace(
                "allow_unproven_gains = false",
                "allow_unproven_gains = true",
            );
        let config = Config::from_toml_str(&text, "t.toml").unwrap();
        assert!(config.controller.allow_unproven_gains);
        assert_eq!(config.controller.k_l, [2.9, 3.2]);
    }

    #[test]
    fn condition_26_does_not_apply_to_controllers_without_learning() {
        let base = paper_text().replace("k_l = [2.9, 2.9]", "k_l = [2.9, 3.2]");
        for kind in ["pd", "adaptive"] {
            let text = base.replace("kind = \"hybrid\"", &format!("kind = \"{kind}\""));
            assert!(Config::from_toml_str(&text, "t.toml").is_ok(), "{kind}");
        }
        let text = base.replace("kind = \"hybrid\"", "kind = \"learning\"");
        assert!(error_line(&text).contains("(26)"));
    }

    #[test]
    fn overrides_replace_the_controller_and_the_duration() {
        let config = Config::paper_default()
            .with_overrides(&Overrides {
                controller: Some(ControllerKind::Pd),
                duration_s: Some(8.0),
            })
            .unwrap();
        assert_eq!(config.controller.kind, ControllerKind::Pd);
        assert_eq!(config.run.duration_s, 8.0);
        assert_eq!(config.trajectory, Config::paper_default().trajectory);
    }

    #[test]
    fn an_invalid_override_is_reported_against_the_command_line() {
        let err = Config::paper_default()
            .with_overrides(&Overrides {
                controller: None,
                duration_s: Some(-1.0),
            })
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "command line: run.duration_s: must be > 0, got -1"
        );
    }

    #[test]
    fn an_override_to_a_learning_controller_checks_condition_26() {
        let text = paper_text()
            .replace("k_l = [2.9, 2.9]", "k_l = [3.5, 2.9]")
            .replace("kind = \"hybrid\"", "kind = \"pd\"");
        let config = Config::from_toml_str(&text, "t.toml").unwrap();
        let err = config
            .with_overrides(&Overrides {
                controller: Some(ControllerKind::Hybrid),
                duration_s: None,
            })
            .unwrap_err();
        assert!(err
            .to_string()
            .starts_with("command line: controller.k_l[0]:"));
    }

    #[test]
    fn a_missing_file_is_a_read_error_naming_the_path() {
        let err = Config::load(Path::new("no/such/halc.toml")).unwrap_err();
        assert!(matches!(err, ConfigError::Read { .. }));
        assert!(err
            .to_string()
            .starts_with("no/such/halc.toml: cannot read"));
    }
}
