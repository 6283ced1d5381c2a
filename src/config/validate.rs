//! Validation: `TryFrom<RawConfig> for Config`, stopping at the first error.
//!
//! Checks run in file order (robot, run, loop, rt, controller, safety, trajectory, plant, record)
//! so the first error reported is the first one a reader of the file meets; the trajectory needs
//! the loop's period, which is checked before it.

use std::collections::HashSet;
use std::path::PathBuf;

use super::arm::{resolve_arm, resolve_plant_urdf, ResolvedArm};
use super::bounds::{
    MAX_CHUNK_MS, MAX_FOURIER_TERMS, MAX_INTERVAL_S, MAX_LIVE_QUEUE_LEN, MAX_LOOP_CYCLES,
    MAX_PERIOD_CYCLES, MAX_RATE_HZ, MAX_RING_CAPACITY, MAX_ROTATE_MB, MAX_RUN_DURATION_S,
    MAX_SAFETY_TIME_S, MAX_SEGMENTS, MAX_SUBSTEPS, MAX_SUMMARY_PERIODS, MAX_TIMER_SLACK_NS,
    MAX_WATCHDOG_MS, MIN_RATE_HZ,
};
use super::raw::{
    RawAdaptationGain, RawConfig, RawJoint, RawRt, RawSafety, RawSegment, RawShape, RawThetaHat0,
    RawTwoLinkPlant, DEFAULT_TORQUE_RATE_PER_S, TWO_LINK_QD_LIMIT_RAD_S, TWO_LINK_Q_LIMIT_RAD,
    TWO_LINK_TORQUE_LIMIT_NM,
};
use super::{
    AdaptationGain, Config, ConfigError, ControllerConfig, JointTrajectory, LiveConfig, LoopConfig,
    PlantConfig, RecordConfig, RobotConfig, RtConfig, RunConfig, SafetyConfig, TrajectoryConfig,
    TwoLinkNominal, TwoLinkPlant,
};
use crate::contract::MAX_NAME_LEN;
use crate::model::urdf::JointLimits;
use crate::trajectory::{Desired, SegmentSpec, ShapeSpec, Trajectory};

/// The bounds of [`super::bounds`] with their words, for [`Check::at_most`].
const ONE_WEEK: (f64, &str) = (MAX_RUN_DURATION_S, "one week");
const ONE_HOUR: (f64, &str) = (MAX_INTERVAL_S, "one hour");
const ONE_MINUTE_S: (f64, &str) = (MAX_SAFETY_TIME_S, "one minute");
const LOOP_CYCLES: (u32, &str) = (MAX_LOOP_CYCLES, "cycles");

/// The length of every `[plant.two_link]` vector and what its entries are.
const TWO_LINKS: (usize, &str) = (2, "one per link of the two-link arm");
/// A start or period is "a whole number of control periods" within this many periods (absorbs
/// decimal rounding such as 0.1 * 3 without admitting a real half-sample).
const WHOLE_PERIODS_TOLERANCE: f64 = 1e-6;
/// Longest robot name (it prefixes every iceoryx2 service name): the contract's limit, so the
/// config accepts exactly the names every entry point accepts.
const MAX_ROBOT_NAME: usize = crate::contract::MAX_ROBOT_NAME_LEN;

/// The error constructors and elementary checks, all bound to one origin and one arm model
/// (which sets the length of per-joint and per-parameter vectors).
struct Check<'a> {
    origin: &'a str,
    arm: &'a ResolvedArm,
}

impl Check<'_> {
    fn invalid(&self, key: impl Into<String>, reason: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            origin: self.origin.to_owned(),
            key: key.into(),
            reason: reason.into(),
        }
    }

    fn out_of_range(&self, key: &str, range: &str, value: impl ToString) -> ConfigError {
        ConfigError::OutOfRange {
            origin: self.origin.to_owned(),
            key: key.to_owned(),
            range: range.to_owned(),
            value: value.to_string(),
        }
    }

    fn not_positive(&self, key: &str, value: impl ToString) -> ConfigError {
        ConfigError::NotPositive {
            origin: self.origin.to_owned(),
            key: key.to_owned(),
            value: value.to_string(),
        }
    }

    fn finite(&self, key: &str, value: f64) -> Result<f64, ConfigError> {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(ConfigError::NotFinite {
                origin: self.origin.to_owned(),
                key: key.to_owned(),
                value,
            })
        }
    }

    fn positive(&self, key: &str, value: f64) -> Result<f64, ConfigError> {
        if self.finite(key, value)? > 0.0 {
            Ok(value)
        } else {
            Err(self.not_positive(key, value))
        }
    }

    fn non_negative(&self, key: &str, value: f64) -> Result<f64, ConfigError> {
        if self.finite(key, value)? >= 0.0 {
            Ok(value)
        } else {
            Err(self.out_of_range(key, ">= 0", value))
        }
    }

    fn at_least_one<T: Copy + PartialOrd + From<u8> + ToString>(
        &self,
        key: &str,
        value: T,
    ) -> Result<T, ConfigError> {
        if value >= T::from(1) {
            Ok(value)
        } else {
            Err(self.out_of_range(key, ">= 1", value))
        }
    }

    /// `value` no larger than its bound `max` (from [`super::bounds`]); `what` says what the
    /// bound is in words, e.g. `"one week"`.
    fn at_most<T: Copy + PartialOrd + ToString>(
        &self,
        key: &str,
        value: T,
        (max, what): (T, &str),
    ) -> Result<T, ConfigError> {
        if value <= max {
            Ok(value)
        } else {
            Err(self.out_of_range(key, &format!("<= {} ({what})", max.to_string()), value))
        }
    }

    /// A count in `[1, max]`.
    fn count<T: Copy + PartialOrd + From<u8> + ToString>(
        &self,
        key: &str,
        value: T,
        bound: (T, &str),
    ) -> Result<T, ConfigError> {
        self.at_most(key, self.at_least_one(key, value)?, bound)
    }

    /// A duration in `(0, max]`.
    fn duration(&self, key: &str, value: f64, bound: (f64, &str)) -> Result<f64, ConfigError> {
        self.at_most(key, self.positive(key, value)?, bound)
    }

    /// A vector of length `len` whose entries each pass `check`.
    fn vector(
        &self,
        key: &str,
        values: &[f64],
        (len, per): (usize, &str),
        check: fn(&Self, &str, f64) -> Result<f64, ConfigError>,
    ) -> Result<Vec<f64>, ConfigError> {
        if values.len() != len {
            return Err(ConfigError::WrongLength {
                origin: self.origin.to_owned(),
                key: key.to_owned(),
                expected: len,
                per: per.to_owned(),
                got: values.len(),
            });
        }
        for (i, &value) in values.iter().enumerate() {
            check(self, &format!("{key}[{i}]"), value)?;
        }
        Ok(values.to_vec())
    }

    /// The model's joint count and what that means, for [`Self::vector`].
    fn per_joint(&self) -> (usize, &str) {
        (self.arm.dof, &self.arm.per_joint)
    }

    /// The model's parameter count and what that means, for [`Self::vector`].
    fn per_parameter(&self) -> (usize, &str) {
        (self.arm.parameter_count, &self.arm.per_parameter)
    }

    fn joints_positive(&self, key: &str, values: &[f64]) -> Result<Vec<f64>, ConfigError> {
        self.vector(key, values, self.per_joint(), Self::positive)
    }

    fn joints_finite(&self, key: &str, values: &[f64]) -> Result<Vec<f64>, ConfigError> {
        self.vector(key, values, self.per_joint(), Self::finite)
    }

    /// A per-joint limit (each > 0): as given, or the default, the two-link arm's `two_link` or
    /// what `pick` takes from each joint's `<limit>` in `urdf` (a URDF arm). A joint whose URDF
    /// gives none (`velocity="0"`, `effort="0"`, no `<limit>`) has no default: the key is then
    /// required.
    fn joint_limit(
        &self,
        key: &str,
        given: Option<&[f64]>,
        two_link: [f64; 2],
        urdf: Option<&[JointLimits]>,
        (attribute, pick): (&str, fn(&JointLimits) -> Option<f64>),
    ) -> Result<Vec<f64>, ConfigError> {
        if let Some(values) = given {
            return self.joints_positive(key, values);
        }
        let Some(limits) = urdf else {
            return Ok(two_link.to_vec());
        };
        limits
            .iter()
            .enumerate()
            .map(|(j, limit)| {
                pick(limit).ok_or_else(|| {
                    self.invalid(
                        key,
                        format!(
                            "is required: the URDF gives joint {} no {attribute} limit \
                             (<limit {attribute}> 0 or absent), so there is no default",
                            self.joint_name(j)
                        ),
                    )
                })
            })
            .collect()
    }

    /// Joint `j`'s name in messages: the URDF's (quoted), or its index.
    fn joint_name(&self, j: usize) -> String {
        match &self.arm.joint_names {
            Some(names) => format!("{:?}", names[j]),
            None => j.to_string(),
        }
    }

    /// `value` [s] as a whole number of control periods `dt` [s], or why it is not one.
    fn whole_periods(
        &self,
        key: &str,
        value_s: f64,
        control: &LoopConfig,
    ) -> Result<u64, ConfigError> {
        let periods = value_s / control.period_s();
        let whole = periods.round();
        if (periods - whole).abs() > WHOLE_PERIODS_TOLERANCE {
            return Err(self.invalid(
                key,
                format!(
                    "must be a whole number of control periods ({} s at loop.rate_hz = {}), \
                     got {value_s} s = {periods} periods",
                    control.period_s(),
                    control.rate_hz
                ),
            ));
        }
        Ok(whole as u64)
    }
}

impl TryFrom<RawConfig> for Config {
    type Error = ConfigError;

    fn try_from(raw: RawConfig) -> Result<Self, ConfigError> {
        let arm = resolve_arm(&raw)?;
        let check = Check {
            origin: &raw.origin,
            arm: &arm,
        };
        let robot = robot(&check, &raw)?;
        let run = RunConfig {
            duration_s: check.duration("run.duration_s", raw.run.duration_s, ONE_WEEK)?,
        };
        let control_loop = control_loop(&check, &raw)?;
        let rt = rt(&check, "rt", &raw.rt, 80)?;
        let controller = controller(&check, &raw, &joint_labels(&raw, &arm))?;
        let safety = safety(&check, &raw, &controller.torque_limit_nm)?;
        let trajectory = trajectory(&check, &raw.trajectory.joint, &control_loop)?;
        summary_periods_bounded(&check, &trajectory, &control_loop, run.duration_s)?;
        trajectory_within_limits(&check, &trajectory, &control_loop, run.duration_s)?;
        let plant = plant(&check, &raw)?;
        let record = record(&check, &raw)?;
        let live = live(&check, &raw)?;
        Ok(Config {
            robot,
            run,
            control_loop,
            rt,
            controller,
            safety,
            trajectory,
            plant,
            record,
            live,
        })
    }
}

fn robot(check: &Check, raw: &RawConfig) -> Result<RobotConfig, ConfigError> {
    let name = &raw.robot.name;
    let allowed = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-';
    if name.is_empty() || name.len() > MAX_ROBOT_NAME || !name.chars().all(allowed) {
        return Err(check.invalid(
            "robot.name",
            format!(
                "must be 1 to {MAX_ROBOT_NAME} characters of [A-Za-z0-9_-] (it prefixes the \
                 iceoryx2 services halc/<name>/...), got {name:?}"
            ),
        ));
    }
    let known = &raw.robot.two_link;
    Ok(RobotConfig {
        urdf: check.arm.urdf.clone(),
        dof: check.arm.dof,
        parameter_count: check.arm.parameter_count,
        name: name.clone(),
        model: raw.robot.model,
        two_link: TwoLinkNominal {
            l1_m: check.positive("robot.two_link.l1_m", known.l1_m)?,
            gravity_m_s2: check.non_negative("robot.two_link.gravity_m_s2", known.gravity_m_s2)?,
        },
    })
}

fn control_loop(check: &Check, raw: &RawConfig) -> Result<LoopConfig, ConfigError> {
    let l = &raw.control_loop;
    let rate_hz = check.positive("loop.rate_hz", l.rate_hz)?;
    if !(MIN_RATE_HZ..=MAX_RATE_HZ).contains(&rate_hz) {
        return Err(check.out_of_range(
            "loop.rate_hz",
            &format!("in [{MIN_RATE_HZ}, {MAX_RATE_HZ}] Hz"),
            rate_hz,
        ));
    }
    let period_ns_exact = 1e9 / rate_hz;
    let period_ns = period_ns_exact.round();
    if period_ns < 1.0 || (period_ns_exact - period_ns).abs() > 1e-6 {
        return Err(check.invalid(
            "loop.rate_hz",
            format!(
                "must give a period of a whole number of nanoseconds (1e9 / rate_hz), got \
                 {rate_hz} Hz = {period_ns_exact} ns"
            ),
        ));
    }
    let period_ns = period_ns as u64;
    let period_us = period_ns as f64 / 1e3;
    let within_period = |key: &str, value_us: u64| {
        if value_us.saturating_mul(1_000) < period_ns {
            Ok(value_us)
        } else {
            Err(check.invalid(
                key,
                format!(
                    "must be below the control period ({period_us} us at loop.rate_hz = \
                     {rate_hz}), got {value_us}"
                ),
            ))
        }
    };
    let deadline_us = within_period("loop.deadline_us", l.deadline_us)?;
    if deadline_us == 0 {
        return Err(check.not_positive("loop.deadline_us", deadline_us));
    }
    Ok(LoopConfig {
        rate_hz,
        period_ns,
        deadline_us,
        max_consecutive_misses: check.count(
            "loop.max_consecutive_misses",
            l.max_consecutive_misses,
            LOOP_CYCLES,
        )?,
        spin_tail_us: within_period("loop.spin_tail_us", l.spin_tail_us)?,
        state_timeout_cycles: check.count(
            "loop.state_timeout_cycles",
            l.state_timeout_cycles,
            LOOP_CYCLES,
        )?,
        status_interval_s: check.duration(
            "loop.status_interval_s",
            l.status_interval_s,
            ONE_HOUR,
        )?,
    })
}

fn rt(
    check: &Check,
    table: &str,
    raw: &RawRt,
    default_priority: u8,
) -> Result<RtConfig, ConfigError> {
    let priority = match raw.priority {
        None => default_priority,
        Some(p @ 1..=99) => p as u8,
        Some(p) => return Err(check.out_of_range(&format!("{table}.priority"), "in [1, 99]", p)),
    };
    let timer_slack_ns = check.at_most(
        &format!("{table}.timer_slack_ns"),
        raw.timer_slack_ns,
        (MAX_TIMER_SLACK_NS, "1 ms"),
    )?;
    Ok(RtConfig {
        scheduler: raw.scheduler,
        priority,
        require_scheduler: raw.require_scheduler,
        lock_memory: raw.lock_memory,
        require_lock_memory: raw.require_lock_memory,
        cpu: raw.cpu,
        require_cpu: raw.require_cpu,
        timer_slack_ns: (timer_slack_ns != 0).then_some(timer_slack_ns),
    })
}

/// `index (name)` of each joint for messages about per-joint gains (the names are validated
/// later, with the trajectory).
fn joint_labels(raw: &RawConfig, arm: &ResolvedArm) -> Vec<String> {
    (0..arm.dof)
        .map(|i| match raw.trajectory.joint.get(i) {
            Some(joint) => format!("{} ({})", i, joint.name),
            None => i.to_string(),
        })
        .collect()
}

fn controller(
    check: &Check,
    raw: &RawConfig,
    joint_names: &[String],
) -> Result<ControllerConfig, ConfigError> {
    let c = &raw.controller;
    let alpha = check.joints_positive("controller.alpha", &c.alpha)?;
    let k = check.joints_positive("controller.k", &c.k)?;
    let k_l = check.joints_positive("controller.k_l", &c.k_l)?;
    let k_a = match &c.k_a {
        RawAdaptationGain::Normalized(n) => {
            let rate = check.finite("controller.k_a.normalized", n.normalized)?;
            if rate <= 0.0 {
                return Err(check.not_positive("controller.k_a.normalized", rate));
            }
            AdaptationGain::Normalized { rate }
        }
        RawAdaptationGain::Values(v) => AdaptationGain::PerParameter(check.vector(
            "controller.k_a",
            v,
            check.per_parameter(),
            Check::positive,
        )?),
        RawAdaptationGain::All(x) => AdaptationGain::PerParameter(check.vector(
            "controller.k_a",
            &vec![*x; check.arm.parameter_count],
            check.per_parameter(),
            Check::positive,
        )?),
    };
    let beta = check.finite("controller.beta", c.beta)?;
    if !(beta > 0.0 && beta < 1.0) {
        return Err(check.out_of_range("controller.beta", "in (0, 1)", beta));
    }
    // Condition (26) bounds the learning term; it says nothing about controllers without one.
    if c.kind.uses_learning() && !c.allow_unproven_gains {
        for i in 0..k.len() {
            let margin = k[i] - k_l[i] / (2.0 * beta);
            if margin <= 0.0 {
                return Err(ConfigError::UnprovenGains {
                    origin: check.origin.to_owned(),
                    key: format!("controller.k_l[{i}]"),
                    joint: joint_names[i].clone(),
                    k: k[i],
                    k_l: k_l[i],
                    beta,
                    margin,
                });
            }
        }
    }
    Ok(ControllerConfig {
        kind: c.kind,
        alpha,
        k,
        k_l,
        k_a,
        beta,
        learning_filter: c.learning_filter,
        allow_unproven_gains: c.allow_unproven_gains,
        torque_limit_nm: check.joint_limit(
            "controller.torque_limit_nm",
            c.torque_limit_nm.as_deref(),
            TWO_LINK_TORQUE_LIMIT_NM,
            check.arm.limits.as_deref(),
            EFFORT,
        )?,
        error_limit_rad: check.joints_positive("controller.error_limit_rad", &c.error_limit_rad)?,
        theta_hat0: theta_hat0(check, &c.theta_hat0)?,
    })
}

/// `controller.theta_hat0`: values, `"zero"`, or `"nominal"` (a URDF arm's own base parameters).
fn theta_hat0(check: &Check, raw: &RawThetaHat0) -> Result<Vec<f64>, ConfigError> {
    let key = "controller.theta_hat0";
    match raw {
        RawThetaHat0::Values(v) => check.vector(key, v, check.per_parameter(), Check::finite),
        RawThetaHat0::Named(name) if name == "zero" => Ok(vec![0.0; check.arm.parameter_count]),
        RawThetaHat0::Named(name) if name == "nominal" => {
            check.arm.nominal.clone().ok_or_else(|| {
                check.invalid(
                    key,
                    "\"nominal\" is the base parameters of the controller's URDF: it needs \
                 robot.model = \"urdf\"",
                )
            })
        }
        RawThetaHat0::Named(other) => Err(check.invalid(
            key,
            format!("must be a list of numbers, \"zero\" or \"nominal\", got {other:?}"),
        )),
    }
}

/// A URDF arm's trajectory stays inside each joint's `<limit lower upper>` over the whole run
/// (sampled at the control period, as the controller will).
fn trajectory_within_limits(
    check: &Check,
    trajectory: &TrajectoryConfig,
    control: &LoopConfig,
    duration_s: f64,
) -> Result<(), ConfigError> {
    let Some(limits) = &check.arm.limits else {
        return Ok(());
    };
    let dt_s = control.period_s();
    // The trajectory module re-checks what `trajectory()` validated; its errors cannot occur.
    let Ok(sampled) = Trajectory::new(&trajectory.segments(), dt_s) else {
        return Ok(());
    };
    let mut desired = Desired::zeros(limits.len());
    // After its last segment starts a joint repeats that segment's period (a whole number of
    // control periods), so sampling beyond the last start plus one period adds nothing.
    let to_k = |t: f64| (t / dt_s).round() as u64;
    let horizon = trajectory
        .joints
        .iter()
        .filter_map(|joint| joint.segments.last())
        .map(|last| to_k(last.start_s) + to_k(last.period_s))
        .max()
        .unwrap_or(0);
    let cycles = to_k(duration_s).min(horizon);
    let mut low = vec![(f64::INFINITY, 0.0); limits.len()];
    let mut high = vec![(f64::NEG_INFINITY, 0.0); limits.len()];
    for k in 0..cycles {
        let t = k as f64 * dt_s;
        sampled.sample_into(t, &mut desired);
        for (j, q) in desired.q.iter().enumerate() {
            if *q < low[j].0 {
                low[j] = (*q, t);
            }
            if *q > high[j].0 {
                high[j] = (*q, t);
            }
        }
    }
    for (j, limit) in limits.iter().enumerate() {
        let Some((lower, upper)) = &limit.position else {
            continue;
        };
        for ((q, t), bound, side) in [(low[j], *lower, "lower"), (high[j], *upper, "upper")] {
            let outside = if side == "lower" {
                q < bound
            } else {
                q > bound
            };
            if outside {
                return Err(check.invalid(
                    format!("trajectory.joint[{j}]"),
                    format!(
                        "reaches q_d = {q:.4} rad at t = {t:.3} s, beyond the URDF's {side} \
                         limit {bound} of joint {:?}",
                        trajectory.joints[j].name
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The run summary holds one window per trajectory period of each joint, allocated before the
/// run: at most [`MAX_SUMMARY_PERIODS`] of them per joint (counted as
/// [`Trajectory::period_windows`] cuts them, on whole control periods).
fn summary_periods_bounded(
    check: &Check,
    trajectory: &TrajectoryConfig,
    control: &LoopConfig,
    duration_s: f64,
) -> Result<(), ConfigError> {
    let to_k = |t: f64| (t / control.period_s()).round() as u64;
    let run_end_k = to_k(duration_s);
    for joint in &trajectory.joints {
        let mut periods = 0u64;
        for (i, seg) in joint.segments.iter().enumerate() {
            let start_k = to_k(seg.start_s);
            let end_k = match joint.segments.get(i + 1) {
                Some(next) => to_k(next.start_s).min(run_end_k),
                None => run_end_k,
            };
            periods += end_k
                .saturating_sub(start_k)
                .div_ceil(to_k(seg.period_s).max(1));
        }
        if periods > MAX_SUMMARY_PERIODS {
            return Err(check.invalid(
                "run.duration_s",
                format!(
                    "gives joint {:?} {periods} trajectory periods, more than the \
                     {MAX_SUMMARY_PERIODS} the run summary holds per joint: shorten the run or \
                     lengthen the joint's periods, got {duration_s} s",
                    joint.name
                ),
            ));
        }
    }
    Ok(())
}

/// A URDF `<limit effort>` (the torque limits' default).
const EFFORT: (&str, fn(&JointLimits) -> Option<f64>) = ("effort", |l| l.effort);
/// A URDF `<limit velocity>` (`safety.qd_limit_rad_s`'s default).
const VELOCITY: (&str, fn(&JointLimits) -> Option<f64>) = ("velocity", |l| l.velocity);

fn safety(
    check: &Check,
    raw: &RawConfig,
    torque_limit_nm: &[f64],
) -> Result<SafetyConfig, ConfigError> {
    let s = &raw.safety;
    let (q_min_rad, q_max_rad) = position_limits(check, s)?;
    Ok(SafetyConfig {
        q_min_rad,
        q_max_rad,
        qd_limit_rad_s: check.joint_limit(
            "safety.qd_limit_rad_s",
            s.qd_limit_rad_s.as_deref(),
            TWO_LINK_QD_LIMIT_RAD_S,
            check.arm.limits.as_deref(),
            VELOCITY,
        )?,
        startup: s.startup,
        start_tolerance_rad: check.positive("safety.start_tolerance_rad", s.start_tolerance_rad)?,
        move_time_s: check.duration("safety.move_time_s", s.move_time_s, ONE_MINUTE_S)?,
        torque_rate_limit_nm_s: match &s.torque_rate_limit_nm_s {
            Some(v) => check.joints_positive("safety.torque_rate_limit_nm_s", v)?,
            None => torque_limit_nm
                .iter()
                .map(|l| l * DEFAULT_TORQUE_RATE_PER_S)
                .collect(),
        },
        saturation_limit_s: check.duration(
            "safety.saturation_limit_s",
            s.saturation_limit_s,
            ONE_MINUTE_S,
        )?,
        theta_norm_limit: s
            .theta_norm_limit
            .map(|v| check.positive("safety.theta_norm_limit", v))
            .transpose()?,
        allow_trajectory_jump: s.allow_trajectory_jump,
    })
}

/// The position interval of each joint: `q_limit_rad` (`[-l, l]`), or `q_min_rad` with
/// `q_max_rad`, or the default: the two-link arm's `[-3.5, 3.5]`, a URDF's `<limit lower upper>`
/// (none for a continuous joint).
fn position_limits(check: &Check, s: &RawSafety) -> Result<(Vec<f64>, Vec<f64>), ConfigError> {
    match (&s.q_limit_rad, &s.q_min_rad, &s.q_max_rad) {
        (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
            let other = if s.q_min_rad.is_some() {
                "safety.q_min_rad"
            } else {
                "safety.q_max_rad"
            };
            Err(check.invalid(
                "safety.q_limit_rad",
                format!(
                    "cannot be given with {other}: give the symmetric q_limit_rad ([-l, l]) or \
                     the interval q_min_rad, q_max_rad, not both"
                ),
            ))
        }
        (Some(l), None, None) => {
            let l = check.joints_positive("safety.q_limit_rad", l)?;
            Ok((l.iter().map(|x| -x).collect(), l))
        }
        (None, Some(_), None) | (None, None, Some(_)) => {
            let (given, missing) = if s.q_min_rad.is_some() {
                ("safety.q_min_rad", "safety.q_max_rad")
            } else {
                ("safety.q_max_rad", "safety.q_min_rad")
            };
            Err(check.invalid(
                missing,
                format!(
                    "is required with {given} (the interval needs both bounds; -inf or inf for \
                     none)"
                ),
            ))
        }
        (None, Some(lower), Some(upper)) => {
            let number = |c: &Check, key: &str, v: f64| {
                if v.is_nan() {
                    Err(c.invalid(key, "must be a number (-inf or inf for no bound), got NaN"))
                } else {
                    Ok(v)
                }
            };
            let lower = check.vector("safety.q_min_rad", lower, check.per_joint(), number)?;
            let upper = check.vector("safety.q_max_rad", upper, check.per_joint(), number)?;
            for (j, (lo, hi)) in lower.iter().zip(&upper).enumerate() {
                if !(lo < hi && *lo < f64::INFINITY && *hi > f64::NEG_INFINITY) {
                    return Err(check.invalid(
                        format!("safety.q_max_rad[{j}]"),
                        format!("must be above safety.q_min_rad[{j}] = {lo}, got {hi}"),
                    ));
                }
            }
            Ok((lower, upper))
        }
        (None, None, None) => Ok(match &check.arm.limits {
            None => (
                TWO_LINK_Q_LIMIT_RAD.iter().map(|l| -l).collect(),
                TWO_LINK_Q_LIMIT_RAD.to_vec(),
            ),
            Some(limits) => limits
                .iter()
                .map(|l| l.position.unwrap_or((f64::NEG_INFINITY, f64::INFINITY)))
                .unzip(),
        }),
    }
}

fn trajectory(
    check: &Check,
    joints: &[RawJoint],
    control: &LoopConfig,
) -> Result<TrajectoryConfig, ConfigError> {
    let (dof, per) = check.per_joint();
    if joints.len() != dof {
        return Err(ConfigError::WrongLength {
            origin: check.origin.to_owned(),
            key: "trajectory.joint".to_owned(),
            expected: dof,
            per: per.to_owned(),
            got: joints.len(),
        });
    }
    let mut names = HashSet::new();
    let mut validated = Vec::with_capacity(dof);
    for (j, joint) in joints.iter().enumerate() {
        let key = format!("trajectory.joint[{j}]");
        if joint.name.trim().is_empty() {
            return Err(check.invalid(format!("{key}.name"), "must not be empty"));
        }
        if joint.name.len() > MAX_NAME_LEN {
            return Err(check.invalid(
                format!("{key}.name"),
                format!(
                    "must be at most {MAX_NAME_LEN} bytes (the drive description's joint-name \
                     field), got {} bytes: {:?}",
                    joint.name.len(),
                    joint.name
                ),
            ));
        }
        if !names.insert(joint.name.as_str()) {
            return Err(check.invalid(
                format!("{key}.name"),
                format!("must be unique, got {:?} twice", joint.name),
            ));
        }
        if let Some(urdf_names) = &check.arm.joint_names {
            if joint.name != urdf_names[j] {
                return Err(check.invalid(
                    format!("{key}.name"),
                    format!(
                        "must be the URDF's joint {j}, {:?} (the trajectory lists the controlled \
                         joints, robot.joints or every movable one, in the URDF's order), got {:?}",
                        urdf_names[j], joint.name
                    ),
                ));
            }
        }
        if joint.segment.is_empty() {
            return Err(check.invalid(
                format!("{key}.segment"),
                format!("joint {:?} needs at least one segment", joint.name),
            ));
        }
        if joint.segment.len() > MAX_SEGMENTS {
            return Err(check.invalid(
                format!("{key}.segment"),
                format!(
                    "must have at most {MAX_SEGMENTS} segments, got {}",
                    joint.segment.len()
                ),
            ));
        }
        let mut segments = Vec::with_capacity(joint.segment.len());
        for (s, raw) in joint.segment.iter().enumerate() {
            let key = format!("{key}.segment[{s}]");
            let previous_start = segments.last().map(|seg: &SegmentSpec| seg.start_s);
            segments.push(segment(check, &key, raw, previous_start, control)?);
        }
        validated.push(JointTrajectory {
            name: joint.name.clone(),
            segments,
        });
    }
    Ok(TrajectoryConfig { joints: validated })
}

fn segment(
    check: &Check,
    key: &str,
    raw: &RawSegment,
    previous_start_s: Option<f64>,
    control: &LoopConfig,
) -> Result<SegmentSpec, ConfigError> {
    let start_key = format!("{key}.start_s");
    let start_s = check.finite(&start_key, raw.start_s)?;
    match previous_start_s {
        None if start_s != 0.0 => {
            return Err(check.invalid(
                &start_key,
                format!("the first segment must start at 0, got {start_s}"),
            ))
        }
        Some(previous) if start_s <= previous => {
            return Err(check.invalid(
                &start_key,
                format!("segment starts must strictly increase, got {start_s} after {previous}"),
            ))
        }
        _ => {}
    }
    check.at_most(&start_key, start_s, ONE_WEEK)?;
    check.whole_periods(&start_key, start_s, control)?;
    let period_key = format!("{key}.period_s");
    let period_s = check.positive(&period_key, raw.period_s)?;
    let period_cycles = check.whole_periods(&period_key, period_s, control)?;
    if period_cycles > MAX_PERIOD_CYCLES {
        return Err(check.invalid(
            &period_key,
            format!(
                "must be at most {MAX_PERIOD_CYCLES} control periods (the learning memory holds \
                 one period; {} s at loop.rate_hz = {}), got {period_s} s = {period_cycles} periods",
                MAX_PERIOD_CYCLES as f64 * control.period_s(),
                control.rate_hz
            ),
        ));
    }

    let natural_period_s = match raw.shape {
        RawShape::PaperQ1 | RawShape::PaperQ3 => Some(4.0),
        RawShape::PaperQ2 => Some(3.0),
        RawShape::Fourier => None,
    };
    if let Some(natural) = natural_period_s {
        for (name, present) in [
            ("offset", raw.offset.is_some()),
            ("cos", raw.cos.is_some()),
            ("sin", raw.sin.is_some()),
        ] {
            if present {
                return Err(check.invalid(
                    format!("{key}.{name}"),
                    "is a Fourier coefficient; it only belongs to shape = \"fourier\"",
                ));
            }
        }
        if period_s != natural {
            return Err(check.invalid(
                &period_key,
                format!("the paper's shape has a fixed period of {natural} s, got {period_s}"),
            ));
        }
    }
    let shape = match raw.shape {
        RawShape::PaperQ1 => ShapeSpec::PaperQ1,
        RawShape::PaperQ2 => ShapeSpec::PaperQ2,
        RawShape::PaperQ3 => ShapeSpec::PaperQ3,
        RawShape::Fourier => {
            let offset = check.finite(&format!("{key}.offset"), raw.offset.unwrap_or(0.0))?;
            let coefficients = |name: &str, values: &Option<Vec<f64>>| {
                let values = values.clone().unwrap_or_default();
                if values.len() > MAX_FOURIER_TERMS {
                    return Err(check.invalid(
                        format!("{key}.{name}"),
                        format!(
                            "must have at most {MAX_FOURIER_TERMS} terms, got {}",
                            values.len()
                        ),
                    ));
                }
                for (i, &value) in values.iter().enumerate() {
                    check.finite(&format!("{key}.{name}[{i}]"), value)?;
                }
                Ok::<_, ConfigError>(values)
            };
            ShapeSpec::Fourier {
                offset,
                cos: coefficients("cos", &raw.cos)?,
                sin: coefficients("sin", &raw.sin)?,
            }
        }
    };
    Ok(SegmentSpec {
        start_s,
        period_s,
        shape,
    })
}

fn plant(check: &Check, raw: &RawConfig) -> Result<PlantConfig, ConfigError> {
    let p = &raw.plant;
    let two_link = two_link_plant(check, &p.two_link)?;
    let urdf = resolve_plant_urdf(raw, check.arm)?;
    Ok(PlantConfig {
        two_link,
        substeps: check.count("plant.substeps", p.substeps, (MAX_SUBSTEPS, "per period"))?,
        clock: p.clock,
        q0_rad: check.joints_finite("plant.q0_rad", &p.q0_rad)?,
        qd0_rad_s: check.joints_finite("plant.qd0_rad_s", &p.qd0_rad_s)?,
        watchdog_ms: check.count(
            "plant.watchdog_ms",
            p.watchdog_ms,
            (MAX_WATCHDOG_MS, "one minute"),
        )?,
        torque_limit_nm: check.joint_limit(
            "plant.torque_limit_nm",
            p.torque_limit_nm.as_deref(),
            TWO_LINK_TORQUE_LIMIT_NM,
            urdf.as_ref().map(|u| &u.limits[..]),
            EFFORT,
        )?,
        urdf: urdf.map(|u| u.config),
        rt: rt(check, "plant.rt", &p.rt, 79)?,
    })
}

/// `[plant.two_link]`: two of everything, whatever `robot.model` says, so the table is always
/// a valid arm.
fn two_link_plant(check: &Check, p: &RawTwoLinkPlant) -> Result<TwoLinkPlant, ConfigError> {
    let pair = |key: &str, values: &[f64]| -> Result<[f64; 2], ConfigError> {
        let v = check.vector(key, values, TWO_LINKS, Check::positive)?;
        Ok([v[0], v[1]])
    };
    let m_kg = pair("plant.two_link.m_kg", &p.m_kg)?;
    let l_m = pair("plant.two_link.l_m", &p.l_m)?;
    let lc_m = pair("plant.two_link.lc_m", &p.lc_m)?;
    let inertia_kgm2 = match &p.inertia_kgm2 {
        Some(given) => pair("plant.two_link.inertia_kgm2", given)?,
        // Thin rods about their centres of mass (the paper does not give I1, I2).
        None => std::array::from_fn(|i| m_kg[i] * l_m[i] * l_m[i] / 12.0),
    };
    Ok(TwoLinkPlant {
        m_kg,
        l_m,
        lc_m,
        inertia_kgm2,
        gravity_m_s2: check.non_negative("plant.two_link.gravity_m_s2", p.gravity_m_s2)?,
    })
}

/// Every topic of both logs (the keys `live.max_rate_hz` accepts).
const LIVE_TOPICS: [&str; 9] = {
    use crate::record::topics as t;
    [
        t::CONTROLLER_JOINT_STATE,
        t::CONTROLLER_TORQUE_COMMAND,
        t::CONTROLLER_STATE,
        t::CONTROLLER_LOOP_TIMING,
        t::CONTROLLER_EVENTS,
        t::CONTROLLER_CHANGES,
        t::PLANT_STATE,
        t::PLANT_TIMING,
        t::PLANT_EVENTS,
    ]
};

fn live(check: &Check, raw: &RawConfig) -> Result<LiveConfig, ConfigError> {
    let l = &raw.live;
    let address = live_address(check, "live.address", &l.address, l.allow_remote)?;
    let plant_address = match &l.plant_address {
        Some(text) => Some(live_address(
            check,
            "live.plant_address",
            text,
            l.allow_remote,
        )?),
        None => None,
    };
    if plant_address == Some(address) && address.port() != 0 {
        return Err(check.invalid(
            "live.plant_address",
            format!("must differ from live.address (both are {address}): each process serves its own channels"),
        ));
    }
    if plant_address.is_none() && address.port() == u16::MAX {
        return Err(check.invalid(
            "live.address",
            "port 65535 leaves no port + 1 for the plant: choose a lower port or set              live.plant_address",
        ));
    }
    for (topic, &hz) in &l.max_rate_hz {
        let key = format!("live.max_rate_hz.\"{topic}\"");
        if !LIVE_TOPICS.contains(&topic.as_str()) {
            return Err(check.invalid(
                key,
                format!(
                    "not a topic of the logs (one of {})",
                    LIVE_TOPICS.join(", ")
                ),
            ));
        }
        check.at_most(&key, check.positive(&key, hz)?, (MAX_RATE_HZ, "100 kHz"))?;
    }
    Ok(LiveConfig {
        enabled: l.enabled,
        address,
        plant_address,
        allow_remote: l.allow_remote,
        queue_len: check.count(
            "live.queue_len",
            l.queue_len,
            (MAX_LIVE_QUEUE_LEN, "messages per client"),
        )?,
        max_rate_hz: l.max_rate_hz.clone(),
    })
}

/// An `IP:port` to serve on: loopback unless `allow_remote` (the protocol has no
/// authentication).
fn live_address(
    check: &Check,
    key: &str,
    text: &str,
    allow_remote: bool,
) -> Result<std::net::SocketAddr, ConfigError> {
    let address: std::net::SocketAddr = text.trim().parse().map_err(|_| {
        check.invalid(
            key,
            format!("must be an IP address and port such as 127.0.0.1:8765, got {text:?}"),
        )
    })?;
    if !address.ip().is_loopback() && !allow_remote {
        return Err(check.invalid(
            key,
            format!(
                "{address} is not a loopback address: the live view has no authentication, so \
                 serving other hosts needs live.allow_remote = true"
            ),
        ));
    }
    Ok(address)
}

fn record(check: &Check, raw: &RawConfig) -> Result<RecordConfig, ConfigError> {
    let r = &raw.record;
    if r.dir.trim().is_empty() {
        return Err(check.invalid("record.dir", "must not be empty"));
    }
    let rotate_s = match r.rotate_s {
        Some(value) => Some(check.duration("record.rotate_s", value, ONE_WEEK)?),
        None => None,
    };
    let rotate_mb = match r.rotate_mb {
        Some(value) => Some(check.count("record.rotate_mb", value, (MAX_ROTATE_MB, "1 TB"))?),
        None => None,
    };
    let group_char = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.');
    if let Some(group) = &r.group {
        if group.is_empty()
            || group.len() > 32
            || group.starts_with('-')
            || !group.chars().all(group_char)
        {
            return Err(check.invalid(
                "record.group",
                format!(
                    "must be a group name (1 to 32 characters of [A-Za-z0-9_.-], not starting \
                     with `-`), got {group:?}"
                ),
            ));
        }
    }
    Ok(RecordConfig {
        group: r.group.clone(),
        enabled: r.enabled,
        dir: PathBuf::from(&r.dir),
        chunk_ms: check.count("record.chunk_ms", r.chunk_ms, (MAX_CHUNK_MS, "one minute"))?,
        sync_interval_s: check.duration("record.sync_interval_s", r.sync_interval_s, ONE_HOUR)?,
        ring_capacity: check.count(
            "record.ring_capacity",
            r.ring_capacity,
            (MAX_RING_CAPACITY, "about 4 minutes at 1 kHz"),
        )?,
        rotate_s,
        rotate_mb,
    })
}
