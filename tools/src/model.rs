//! `halc model`: what halc makes of a URDF, to check it against another library.
//!
//! [`inspect`] gives the chain's structure (joints, lumped links), its standard parameters and
//! its base parameters; [`evaluate`] gives its dynamics at given states: inverse dynamics, `M`,
//! `g`, the Christoffel `C`, the regressor `Y(q, qd, qd, qdd)` and the Slotine-Li regressor
//! `Y(q, qd, v, a)`. Both are plain data (serde) for `--json`; [`Inspection`] also prints as a
//! table.

use std::fmt;
use std::path::{Path, PathBuf};

use halc::model::chain::{BaseParameters, Chain, JointKind, BODY_PARAMETERS};
use halc::model::urdf::{load_urdf_with, UrdfArm, UrdfError, UrdfOptions};
use nalgebra::{DMatrix, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Gravity when none is given [m/s^2]: Pinocchio's default, in the root link's frame.
pub const DEFAULT_GRAVITY: [f64; 3] = [0.0, 0.0, -9.81];

/// Which model to build: the URDF, the joint subset and gravity.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelSpec {
    /// The URDF file.
    pub urdf: PathBuf,
    /// The controlled joints (`None`: every movable joint).
    pub joints: Option<Vec<String>>,
    /// Positions [rad or m] of the joints left out (unlisted ones: 0).
    pub held: Vec<(String, f64)>,
    /// Gravity in the root link's frame [m/s^2].
    pub gravity: [f64; 3],
}

/// Why a model or its states cannot be used.
#[derive(Debug, Error)]
pub enum ModelError {
    /// The URDF cannot be read or used.
    #[error(transparent)]
    Urdf(#[from] UrdfError),
    /// The states file cannot be read.
    #[error("{path}: cannot read the states: {source}")]
    ReadStates {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The states file is not `{"states": [...]}` with the documented fields.
    #[error("{path}: not a states file: {at}: {source} (expected {{\"states\": [{{\"q\": [...], \"qd\": [...], \"qdd\": [...], \"v\": [...], \"a\": [...]}}]}}, v and a optional)")]
    StatesJson {
        /// The file.
        path: PathBuf,
        /// Where in the JSON (e.g. `states[2]`).
        at: String,
        /// The JSON error.
        #[source]
        source: serde_json::Error,
    },
    /// A vector of a state has the wrong length.
    #[error(
        "{origin}: state {index}: `{field}` has {len} entries, the arm has {dof} joints ({joints})"
    )]
    Length {
        /// Where the states came from.
        origin: String,
        /// The state's index (from 0).
        index: usize,
        /// The field.
        field: &'static str,
        /// Its length.
        len: usize,
        /// The number of joints.
        dof: usize,
        /// The joints, comma-separated.
        joints: String,
    },
    /// Only one of `v` and `a`.
    #[error(
        "{origin}: state {index}: `{given}` is given without `{missing}` (give both or neither)"
    )]
    HalfReference {
        /// Where the states came from.
        origin: String,
        /// The state's index (from 0).
        index: usize,
        /// The field given.
        given: &'static str,
        /// The field missing.
        missing: &'static str,
    },
}

/// Parses `x,y,z` (three finite numbers).
pub fn parse_vector3(text: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [x, y, z] = parts.as_slice() else {
        return Err(format!(
            "expected three comma-separated numbers x,y,z, got {} value(s)",
            parts.len()
        ));
    };
    let number = |s: &str| match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("`{s}` is not a finite number")),
    };
    Ok([number(x)?, number(y)?, number(z)?])
}

/// Parses `joint=position` (a finite number).
pub fn parse_hold(text: &str) -> Result<(String, f64), String> {
    let Some((name, value)) = text.split_once('=') else {
        return Err(format!("expected JOINT=POSITION, got `{text}`"));
    };
    match value.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok((name.trim().to_owned(), v)),
        _ => Err(format!("`{}` is not a finite number", value.trim())),
    }
}

/// Loads the arm that `spec` describes.
pub fn load(spec: &ModelSpec) -> Result<UrdfArm, ModelError> {
    let options = UrdfOptions {
        joints: spec.joints.clone(),
        held: spec.held.clone(),
    };
    Ok(load_urdf_with(
        &spec.urdf,
        Vector3::from(spec.gravity),
        &options,
    )?)
}

/// One joint of the chain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointDetail {
    /// The joint's name.
    pub name: String,
    /// `revolute` or `prismatic` (a URDF `continuous` joint is revolute without position
    /// limits).
    #[serde(rename = "type")]
    pub kind: String,
    /// Unit axis in the joint frame.
    pub axis: [f64; 3],
    /// The parent joint (`None`: the base).
    pub parent: Option<String>,
    /// Position limits [rad or m] (`None`: none).
    pub lower: Option<f64>,
    /// See `lower`.
    pub upper: Option<f64>,
    /// Speed limit [rad/s or m/s].
    pub velocity: Option<f64>,
    /// Effort limit [N m or N].
    pub effort: Option<f64>,
}

/// A link lumped into a moving body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lumped {
    /// The URDF link.
    pub link: String,
    /// The joint whose body it joined.
    pub body: String,
}

/// The standard parameters: 10 per body, `[m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz,
/// I_yz, I_zz]` in the joint frame, about its origin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StandardParameters {
    /// `m[1]`, `m c_x[1]`, ... (joints numbered from 1).
    pub names: Vec<String>,
    /// The URDF's values.
    pub values: Vec<f64>,
}

/// The base parameters (numerical, Gautier-Khalil; the earliest columns independent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BaseParameterSet {
    /// How many.
    pub count: usize,
    /// Each as its combination of standard parameters, e.g. `I_zz[1] + 0.425000 m c_x[2]`.
    pub names: Vec<String>,
    /// The standard parameter each one is built on.
    pub independent: Vec<String>,
    /// Their values for the URDF's parameters.
    pub values: Vec<f64>,
}

/// What `halc model inspect` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Inspection {
    /// The URDF file.
    pub urdf: String,
    /// The robot's name in the URDF.
    pub robot_name: String,
    /// Gravity [m/s^2] in the root link's frame.
    pub gravity: [f64; 3],
    /// The number of joints.
    pub dof: usize,
    /// The joints' names, in the chain's (depth-first) order.
    pub joints: Vec<String>,
    /// Each joint.
    pub joint_details: Vec<JointDetail>,
    /// Links lumped into moving bodies (fixed joints, and held joints outside the subset).
    pub lumped: Vec<Lumped>,
    /// pi.
    pub standard_parameters: StandardParameters,
    /// beta.
    pub base_parameters: BaseParameterSet,
}

/// The structure and parameters of the arm `spec` describes.
pub fn inspect(spec: &ModelSpec) -> Result<Inspection, ModelError> {
    let arm = load(spec)?;
    Ok(inspection(&spec.urdf.display().to_string(), &arm))
}

/// The [`Inspection`] of a loaded arm (`urdf` names its file).
pub fn inspection(urdf: &str, arm: &UrdfArm) -> Inspection {
    let chain = &arm.chain;
    let joints = chain.joints();
    let joint_details = joints
        .iter()
        .zip(&arm.limits)
        .map(|(j, limits)| JointDetail {
            name: j.name.clone(),
            kind: match j.kind {
                JointKind::Revolute => "revolute",
                JointKind::Prismatic => "prismatic",
            }
            .to_owned(),
            axis: j.axis.into_inner().into(),
            parent: j.parent.map(|p| joints[p].name.clone()),
            lower: limits.position.map(|(lo, _)| lo),
            upper: limits.position.map(|(_, hi)| hi),
            velocity: limits.velocity,
            effort: limits.effort,
        })
        .collect();
    let names = chain.parameter_names();
    let values = chain.parameters();
    let base = BaseParameters::of(chain);
    Inspection {
        urdf: urdf.to_owned(),
        robot_name: arm.robot_name.clone(),
        gravity: chain.gravity().into(),
        dof: chain.dof(),
        joints: joints.iter().map(|j| j.name.clone()).collect(),
        joint_details,
        lumped: arm
            .lumped
            .iter()
            .map(|(link, body)| Lumped {
                link: link.clone(),
                body: body.clone(),
            })
            .collect(),
        base_parameters: BaseParameterSet {
            count: base.count(),
            names: base.describe(&names),
            independent: base.independent.iter().map(|&c| names[c].clone()).collect(),
            values: base.from_standard(&values),
        },
        standard_parameters: StandardParameters { names, values },
    }
}

fn optional(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "-".to_owned(), |v| format!("{v:.decimals$}"))
}

impl fmt::Display for Inspection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [gx, gy, gz] = self.gravity;
        writeln!(
            f,
            "{}: robot `{}`, {} joints, gravity [{gx}, {gy}, {gz}] m/s^2",
            self.urdf, self.robot_name, self.dof
        )?;
        writeln!(f)?;
        let width = self
            .joints
            .iter()
            .map(String::len)
            .max()
            .unwrap_or(0)
            .max(5);
        writeln!(
            f,
            "  # {:width$}  {:9}  {:20}  {:>9}  {:>9}  {:>8}  {:>8}  parent",
            "joint", "type", "axis", "lower", "upper", "velocity", "effort"
        )?;
        for (i, j) in self.joint_details.iter().enumerate() {
            let [ax, ay, az] = j.axis;
            writeln!(
                f,
                "{:>3} {:width$}  {:9}  {:20}  {:>9}  {:>9}  {:>8}  {:>8}  {}",
                i + 1,
                j.name,
                j.kind,
                format!("[{ax}, {ay}, {az}]"),
                optional(j.lower, 4),
                optional(j.upper, 4),
                optional(j.velocity, 2),
                optional(j.effort, 1),
                j.parent.as_deref().unwrap_or("(base)"),
            )?;
        }
        writeln!(f)?;
        if self.lumped.is_empty() {
            writeln!(f, "lumped links (with mass): none")?;
        } else {
            writeln!(f, "lumped links (with mass; link -> body of joint):")?;
            for l in &self.lumped {
                writeln!(f, "  {} -> {}", l.link, l.body)?;
            }
        }
        writeln!(f)?;
        writeln!(
            f,
            "standard parameters ({}; per body, in its joint frame, about the joint's origin):",
            self.standard_parameters.values.len()
        )?;
        const COLUMNS: [&str; BODY_PARAMETERS] = [
            "m", "m c_x", "m c_y", "m c_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz",
        ];
        write!(f, "  # {:width$}", "joint")?;
        for c in COLUMNS {
            write!(f, " {c:>12}")?;
        }
        writeln!(f)?;
        for (i, (name, values)) in self
            .joints
            .iter()
            .zip(self.standard_parameters.values.chunks(BODY_PARAMETERS))
            .enumerate()
        {
            write!(f, "{:>3} {name:width$}", i + 1)?;
            for v in values {
                write!(f, " {v:>12.6}")?;
            }
            writeln!(f)?;
        }
        writeln!(f)?;
        writeln!(
            f,
            "base parameters: {} of {} (each a combination of standard ones):",
            self.base_parameters.count,
            self.standard_parameters.values.len()
        )?;
        for (i, (name, value)) in self
            .base_parameters
            .names
            .iter()
            .zip(&self.base_parameters.values)
            .enumerate()
        {
            writeln!(f, "{:>4}  {value:>12.6}  {name}", i + 1)?;
        }
        Ok(())
    }
}

/// One input state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateInput {
    /// Position.
    pub q: Vec<f64>,
    /// Velocity.
    pub qd: Vec<f64>,
    /// Acceleration.
    pub qdd: Vec<f64>,
    /// Reference velocity (with `a`: the Slotine-Li regressor).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub v: Option<Vec<f64>>,
    /// Reference acceleration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub a: Option<Vec<f64>>,
}

/// The states file: `{"states": [...]}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StatesFile {
    /// The states.
    pub states: Vec<StateInput>,
}

/// Reads a states file.
pub fn read_states(path: &Path) -> Result<Vec<StateInput>, ModelError> {
    let text = std::fs::read_to_string(path).map_err(|source| ModelError::ReadStates {
        path: path.to_path_buf(),
        source,
    })?;
    let de = &mut serde_json::Deserializer::from_str(&text);
    let file: StatesFile = serde_path_to_error::deserialize(de).map_err(|err| {
        let at = match err.path().to_string() {
            p if p == "." => "the top level".to_owned(),
            p => p,
        };
        ModelError::StatesJson {
            path: path.to_path_buf(),
            at,
            source: err.into_inner(),
        }
    })?;
    Ok(file.states)
}

/// The results at one state. Matrices are lists of rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(non_snake_case)]
pub struct StateOutput {
    /// Inverse dynamics `M(q) qdd + C(q, qd) qd + g(q)`.
    pub tau: Vec<f64>,
    /// The mass matrix.
    pub M: Vec<Vec<f64>>,
    /// The gravity torque.
    pub g: Vec<f64>,
    /// The Christoffel Coriolis matrix `C(q, qd)`.
    pub C: Vec<Vec<f64>>,
    /// `Y(q, qd, qd, qdd)` (n x 10n): `Y pi = tau`.
    pub Y: Vec<Vec<f64>>,
    /// `Y(q, qd, v, a)`: `Y_ref pi = M a + C v + g`; only when the state has `v` and `a`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub Y_ref: Option<Vec<Vec<f64>>>,
}

/// What `halc model eval` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// The joints, the order of every vector and of every matrix's rows and columns.
    pub joints: Vec<String>,
    /// The URDF's standard parameters pi (the columns of `Y`).
    pub parameters: Vec<f64>,
    /// One per input state, in order.
    pub states: Vec<StateOutput>,
}

fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    m.row_iter().map(|r| r.iter().copied().collect()).collect()
}

/// Checks every state's lengths against the chain (`origin` names the states in errors).
fn check_states(chain: &Chain, states: &[StateInput], origin: &str) -> Result<(), ModelError> {
    let dof = chain.dof();
    let joints = || {
        chain
            .joints()
            .iter()
            .map(|j| j.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    for (index, s) in states.iter().enumerate() {
        let fields = [
            ("q", Some(&s.q)),
            ("qd", Some(&s.qd)),
            ("qdd", Some(&s.qdd)),
            ("v", s.v.as_ref()),
            ("a", s.a.as_ref()),
        ];
        for (field, value) in fields {
            if let Some(value) = value.filter(|v| v.len() != dof) {
                return Err(ModelError::Length {
                    origin: origin.to_owned(),
                    index,
                    field,
                    len: value.len(),
                    dof,
                    joints: joints(),
                });
            }
        }
        let half = match (&s.v, &s.a) {
            (Some(_), None) => Some(("v", "a")),
            (None, Some(_)) => Some(("a", "v")),
            _ => None,
        };
        if let Some((given, missing)) = half {
            return Err(ModelError::HalfReference {
                origin: origin.to_owned(),
                index,
                given,
                missing,
            });
        }
    }
    Ok(())
}

/// The dynamics of `chain` at every state (`origin` names the states in errors).
pub fn evaluate(
    chain: &Chain,
    states: &[StateInput],
    origin: &str,
) -> Result<Evaluation, ModelError> {
    check_states(chain, states, origin)?;
    let n = chain.dof();
    let (mut m, mut c, mut y) = (
        DMatrix::zeros(n, n),
        DMatrix::zeros(n, n),
        DMatrix::zeros(n, BODY_PARAMETERS * n),
    );
    let out = states
        .iter()
        .map(|s| {
            let (mut tau, mut g) = (vec![0.0; n], vec![0.0; n]);
            chain.inverse_dynamics_into(&s.q, &s.qd, &s.qdd, &mut tau);
            chain.mass_matrix_into(&s.q, &mut m);
            chain.gravity_into(&s.q, &mut g);
            chain.coriolis_into(&s.q, &s.qd, &mut c);
            chain.regressor_into(&s.q, &s.qd, &s.qd, &s.qdd, &mut y);
            let y_plain = rows(&y);
            let y_ref = match (&s.v, &s.a) {
                (Some(v), Some(a)) => {
                    chain.regressor_into(&s.q, &s.qd, v, a, &mut y);
                    Some(rows(&y))
                }
                _ => None,
            };
            StateOutput {
                tau,
                M: rows(&m),
                g,
                C: rows(&c),
                Y: y_plain,
                Y_ref: y_ref,
            }
        })
        .collect();
    Ok(Evaluation {
        joints: chain.joints().iter().map(|j| j.name.clone()).collect(),
        parameters: chain.parameters(),
        states: out,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vectors_parse_and_bad_ones_are_named() {
        assert_eq!(parse_vector3("0, 0,-9.81"), Ok([0.0, 0.0, -9.81]));
        assert!(parse_vector3("0,0").unwrap_err().contains("got 2 value(s)"));
        assert!(parse_vector3("0,0,up")
            .unwrap_err()
            .contains("`up` is not a finite number"));
        assert!(parse_vector3("0,0,inf").is_err());
        assert_eq!(
            parse_hold("wrist_1_joint=-0.5"),
            Ok(("wrist_1_joint".into(), -0.5))
        );
        assert!(parse_hold("wrist_1_joint")
            .unwrap_err()
            .contains("JOINT=POSITION"));
        assert!(parse_hold("j=x")
            .unwrap_err()
            .contains("`x` is not a finite number"));
    }
}
