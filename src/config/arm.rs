//! The arm a config describes, resolved before the rest is validated: its joint and parameter
//! counts (which set the lengths of per-joint and per-parameter vectors), and for a URDF arm the
//! resolved files, the joint selection (`[robot] joints`, `held`), the controller's joint names,
//! its nominal base parameters and its `<limit>`s (the defaults of the safety and torque limits).

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};

use super::raw::RawConfig;
use super::{ArmModelKind, ConfigError, PayloadConfig, UrdfPlantConfig, UrdfRobotConfig};
use crate::model::chain::UrdfRegressor;
use crate::model::urdf::{JointLimits, PayloadError, UrdfArm, UrdfError, UrdfOptions, UrdfProblem};
use crate::model::RegressorModel as _;
use crate::record::MAX_PARAMS;

/// The resolved arm.
#[derive(Debug, Clone)]
pub(super) struct ResolvedArm {
    pub dof: usize,
    pub parameter_count: usize,
    /// What a per-joint vector's entries are, for length errors.
    pub per_joint: String,
    /// What a per-parameter vector's entries are.
    pub per_parameter: String,
    pub urdf: Option<UrdfRobotConfig>,
    /// The URDF's controlled joints, in chain order.
    pub joint_names: Option<Vec<String>>,
    /// The base parameters of the controller's URDF.
    pub nominal: Option<Vec<f64>>,
    /// Each controlled joint's `<limit>` in the controller's URDF: the trajectory check and the
    /// defaults of the safety limits and `controller.torque_limit_nm`.
    pub limits: Option<Vec<JointLimits>>,
}

/// `[plant.urdf]` resolved, with the `<limit>`s of the plant's URDF (the default of
/// `plant.torque_limit_nm`).
#[derive(Debug, Clone)]
pub(super) struct ResolvedPlantUrdf {
    pub config: UrdfPlantConfig,
    pub limits: Vec<JointLimits>,
}

fn invalid(origin: &str, key: &str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        origin: origin.to_owned(),
        key: key.to_owned(),
        reason: reason.into(),
    }
}

/// `file` resolved against the config file's folder (the current directory for text without
/// a file), made absolute so that a stored config names the same file (and its copy in a log).
fn resolve(base: Option<&Path>, file: &str) -> PathBuf {
    let path = Path::new(file);
    let joined = match base {
        Some(dir) if path.is_relative() => dir.join(path),
        _ => path.to_path_buf(),
    };
    std::path::absolute(&joined).unwrap_or(joined)
}

fn gravity(origin: &str, key: &str, g: [f64; 3]) -> Result<[f64; 3], ConfigError> {
    if g.iter().all(|v| v.is_finite()) {
        Ok(g)
    } else {
        Err(invalid(origin, key, format!("must be finite, got {g:?}")))
    }
}

/// Resolves `[robot]`'s arm.
pub(super) fn resolve_arm(raw: &RawConfig) -> Result<ResolvedArm, ConfigError> {
    let origin = raw.origin.as_str();
    match raw.robot.model {
        ArmModelKind::TwoLink => {
            for (key, given) in [
                ("robot.urdf", raw.robot.urdf.is_some()),
                ("robot.joints", raw.robot.joints.is_some()),
                ("robot.held", raw.robot.held.is_some()),
            ] {
                if given {
                    return Err(invalid(
                        origin,
                        key,
                        "is only read with robot.model = \"urdf\" (the two-link arm has its two \
                         joints)",
                    ));
                }
            }
            Ok(ResolvedArm {
                dof: 2,
                parameter_count: 5,
                per_joint: "one per joint of the two-link arm".to_owned(),
                per_parameter: "one per parameter of the two-link regressor".to_owned(),
                urdf: None,
                joint_names: None,
                nominal: None,
                limits: None,
            })
        }
        ArmModelKind::Urdf => {
            let Some(u) = &raw.robot.urdf else {
                return Err(ConfigError::MissingKey {
                    origin: origin.to_owned(),
                    line: None,
                    key: "robot.urdf.file".to_owned(),
                });
            };
            let path = resolve(raw.base_dir.as_deref(), &u.file);
            let robot_key = |e: &UrdfError| {
                let key = match e {
                    UrdfError::Invalid { problem, .. } => selection_key(problem),
                    _ => None,
                };
                key.unwrap_or("robot.urdf.file")
            };
            let file = raw
                .urdf_source
                .read(&path)
                .map_err(|e| urdf_error(raw, robot_key(&e), &path, e))?;
            let robot = UrdfRobotConfig {
                file,
                gravity_m_s2: gravity(origin, "robot.urdf.gravity_m_s2", u.gravity_m_s2)?,
                selection: UrdfOptions {
                    joints: raw.robot.joints.clone(),
                    held: raw
                        .robot
                        .held
                        .iter()
                        .flatten()
                        .map(|(joint, q)| (joint.clone(), *q))
                        .collect(),
                },
            };
            let arm = robot
                .load()
                .map_err(|e| urdf_error(raw, robot_key(&e), &path, e))?;
            let names: Vec<String> = arm.chain.joints().iter().map(|j| j.name.clone()).collect();
            let model = UrdfRegressor::new(arm.chain.clone());
            let parameter_count = model.parameter_count();
            if parameter_count > MAX_PARAMS {
                return Err(invalid(
                    origin,
                    "robot.urdf.file",
                    format!(
                        "the arm has {parameter_count} base parameters; logs hold at most \
                         {MAX_PARAMS}"
                    ),
                ));
            }
            let label = path.file_name().map_or_else(
                || path.display().to_string(),
                |n| n.to_string_lossy().into(),
            );
            let which = if robot.selection.joints.is_some() {
                "controlled joint (robot.joints)"
            } else {
                "movable joint"
            };
            Ok(ResolvedArm {
                dof: names.len(),
                parameter_count,
                per_joint: format!("one per {which} of {label}: {}", names.join(", ")),
                per_parameter: format!("one per base parameter of {label}"),
                urdf: Some(robot),
                joint_names: Some(names),
                nominal: Some(model.nominal_parameters()),
                limits: Some(arm.limits),
            })
        }
    }
}

/// A URDF problem as a config error at `key`: [`ConfigError::StoredUrdf`] when the text of
/// `path` is a stored copy, so that a log's damaged copy is told apart from a bad config.
fn urdf_error(raw: &RawConfig, key: &str, path: &Path, e: UrdfError) -> ConfigError {
    if raw.urdf_source.has_copy(path) {
        ConfigError::StoredUrdf {
            origin: raw.origin.clone(),
            key: key.to_owned(),
            urdf: path.to_path_buf(),
            source: Box::new(e),
        }
    } else {
        invalid(&raw.origin, key, e.to_string())
    }
}

/// The config key of a problem with `[robot] joints` or `held` (`None`: another problem).
fn selection_key(problem: &UrdfProblem) -> Option<&'static str> {
    match problem {
        UrdfProblem::UnknownJoint { .. }
        | UrdfProblem::NoJointSelected
        | UrdfProblem::SelectedTwice { .. } => Some("robot.joints"),
        UrdfProblem::HeldUnknown { .. }
        | UrdfProblem::HeldSelected { .. }
        | UrdfProblem::HeldTwice { .. }
        | UrdfProblem::HeldOutsideLimits { .. } => Some("robot.held"),
        _ => None,
    }
}

/// Resolves `[plant.urdf]` against the controller's URDF (the defaults) and checks that the
/// plant's arm, loaded with the controller's joint selection, has the controller's joints and
/// that its payload can be attached.
pub(super) fn resolve_plant_urdf(
    raw: &RawConfig,
    arm: &ResolvedArm,
) -> Result<Option<ResolvedPlantUrdf>, ConfigError> {
    let origin = raw.origin.as_str();
    let (Some(robot), Some(names)) = (&arm.urdf, &arm.joint_names) else {
        if raw.plant.urdf.is_some() {
            return Err(invalid(
                origin,
                "plant.urdf",
                "is only read with robot.model = \"urdf\"",
            ));
        }
        return Ok(None);
    };
    let p = raw.plant.urdf.clone().unwrap_or_default();
    let path = p.file.as_deref().map_or_else(
        || robot.file.path().to_path_buf(),
        |f| resolve(raw.base_dir.as_deref(), f),
    );
    // The controller's file is read once: both arms are built from the same text.
    let file = if path == robot.file.path() {
        robot.file.clone()
    } else {
        raw.urdf_source
            .read(&path)
            .map_err(|e| urdf_error(raw, "plant.urdf.file", &path, e))?
    };
    let g = match p.gravity_m_s2 {
        Some(g) => gravity(origin, "plant.urdf.gravity_m_s2", g)?,
        None => robot.gravity_m_s2,
    };
    let payload = match &p.payload {
        None => None,
        Some(pl) if !(pl.mass_kg.is_finite() && pl.mass_kg > 0.0) => {
            return Err(invalid(
                origin,
                "plant.urdf.payload.mass_kg",
                format!("must be positive, got {}", pl.mass_kg),
            ));
        }
        Some(pl) => Some(PayloadConfig {
            link: pl.link.clone(),
            mass_kg: pl.mass_kg,
            com_m: pl.com_m,
            inertia_kgm2: pl.inertia_kgm2,
        }),
    };
    let resolved = UrdfPlantConfig {
        file,
        gravity_m_s2: g,
        selection: robot.selection.clone(),
        payload,
    };
    // Load it as the experiment will, so that every problem is a config error.
    let plant = resolved.load().map_err(|e| match e {
        PlantArmError::Urdf(e) if raw.urdf_source.has_copy(&path) => {
            urdf_error(raw, "plant.urdf.file", &path, e)
        }
        PlantArmError::Urdf(e) => invalid(
            origin,
            "plant.urdf.file",
            format!("{e} (loaded with robot.joints and robot.held)"),
        ),
        PlantArmError::Payload(e) => invalid(origin, "plant.urdf.payload", e.to_string()),
    })?;
    let plant_names: Vec<&str> = plant
        .chain
        .joints()
        .iter()
        .map(|j| j.name.as_str())
        .collect();
    if plant_names != *names {
        return Err(invalid(
            origin,
            "plant.urdf.file",
            format!(
                "its movable joints {plant_names:?} are not the controller's {names:?} (the \
                 plant may differ in inertias and payload, not in joints)"
            ),
        ));
    }
    Ok(Some(ResolvedPlantUrdf {
        config: resolved,
        limits: plant.limits,
    }))
}

impl UrdfRobotConfig {
    /// The controller's URDF arm (its nominal model), with the configured joint selection.
    pub fn load(&self) -> Result<UrdfArm, UrdfError> {
        self.file
            .load_with(Vector3::from(self.gravity_m_s2), &self.selection)
    }
}

/// Why the plant's URDF arm cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum PlantArmError {
    /// The URDF.
    #[error("{0}")]
    Urdf(#[source] UrdfError),
    /// The payload.
    #[error("{0}")]
    Payload(#[source] PayloadError),
}

impl UrdfPlantConfig {
    /// The simulated arm's URDF, with the controller's joint selection and its payload attached.
    pub fn load(&self) -> Result<UrdfArm, PlantArmError> {
        let mut arm = self
            .file
            .load_with(Vector3::from(self.gravity_m_s2), &self.selection)
            .map_err(PlantArmError::Urdf)?;
        if let Some(p) = &self.payload {
            arm.add_payload(
                &p.link,
                p.mass_kg,
                Vector3::from(p.com_m),
                Matrix3::from_diagonal(&Vector3::from(p.inertia_kgm2)),
            )
            .map_err(PlantArmError::Payload)?;
        }
        Ok(arm)
    }
}
