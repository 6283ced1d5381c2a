//! The arm a config describes, resolved before the rest is validated: its joint and parameter
//! counts (which set the lengths of per-joint and per-parameter vectors), and for a URDF arm the
//! resolved files, the controller's joint names and its nominal base parameters.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};

use super::raw::RawConfig;
use super::{ArmModelKind, ConfigError, PayloadConfig, UrdfPlantConfig, UrdfRobotConfig};
use crate::model::chain::UrdfRegressor;
use crate::model::urdf::{load_urdf, PayloadError, UrdfArm, UrdfError};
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
    /// Each joint's position range from the URDF (`None`: continuous), for the trajectory check.
    pub position_limits: Option<Vec<Option<(f64, f64)>>>,
}

fn invalid(origin: &str, key: &str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        origin: origin.to_owned(),
        key: key.to_owned(),
        reason: reason.into(),
    }
}

/// `file` resolved against the config file's folder (the current directory for text without
/// a file), made absolute so that a stored config names the same file.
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
            if raw.robot.urdf.is_some() {
                return Err(invalid(
                    origin,
                    "robot.urdf",
                    "is only read with robot.model = \"urdf\"",
                ));
            }
            Ok(ResolvedArm {
                dof: 2,
                parameter_count: 5,
                per_joint: "one per joint of the two-link arm".to_owned(),
                per_parameter: "one per parameter of the two-link regressor".to_owned(),
                urdf: None,
                joint_names: None,
                nominal: None,
                position_limits: None,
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
            let robot = UrdfRobotConfig {
                file: resolve(raw.base_dir.as_deref(), &u.file),
                gravity_m_s2: gravity(origin, "robot.urdf.gravity_m_s2", u.gravity_m_s2)?,
            };
            let arm = robot
                .load()
                .map_err(|e| invalid(origin, "robot.urdf.file", e.to_string()))?;
            let names: Vec<String> = arm.chain.joints().iter().map(|j| j.name.clone()).collect();
            let position_limits = arm.limits.iter().map(|l| l.position).collect();
            let model = UrdfRegressor::new(arm.chain);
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
            let label = robot.file.file_name().map_or_else(
                || robot.file.display().to_string(),
                |n| n.to_string_lossy().into(),
            );
            Ok(ResolvedArm {
                dof: names.len(),
                parameter_count,
                per_joint: format!("one per movable joint of {label}: {}", names.join(", ")),
                per_parameter: format!("one per base parameter of {label}"),
                urdf: Some(robot),
                joint_names: Some(names),
                nominal: Some(model.nominal_parameters()),
                position_limits: Some(position_limits),
            })
        }
    }
}

/// Resolves `[plant.urdf]` against the controller's URDF (the defaults) and checks that the
/// plant's arm has the controller's joints and that its payload can be attached.
pub(super) fn resolve_plant_urdf(
    raw: &RawConfig,
    arm: &ResolvedArm,
) -> Result<Option<UrdfPlantConfig>, ConfigError> {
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
    let file = p.file.as_deref().map_or_else(
        || robot.file.clone(),
        |f| resolve(raw.base_dir.as_deref(), f),
    );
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
        payload,
    };
    // Load it as the experiment will, so that every problem is a config error.
    let plant = resolved.load().map_err(|e| match e {
        PlantArmError::Urdf(e) => invalid(origin, "plant.urdf.file", e.to_string()),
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
    Ok(Some(resolved))
}

impl UrdfRobotConfig {
    /// The controller's URDF arm (its nominal model).
    pub fn load(&self) -> Result<UrdfArm, UrdfError> {
        load_urdf(&self.file, Vector3::from(self.gravity_m_s2))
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
    /// The simulated arm's URDF with its payload attached.
    pub fn load(&self) -> Result<UrdfArm, PlantArmError> {
        let mut arm =
            load_urdf(&self.file, Vector3::from(self.gravity_m_s2)).map_err(PlantArmError::Urdf)?;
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
