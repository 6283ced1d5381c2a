//! A [`Chain`] from a URDF: the movable joints (revolute, continuous, prismatic) in depth-first
//! order from the root (joints in file order at each link; the order Pinocchio uses for serial
//! chains); links on fixed joints lumped into the moving body before them (links fixed to the
//! root belong to the base and are dropped); visual and collision geometry ignored. The XML is
//! read with roxmltree ([`xml`]), so every problem names its element and line.

mod xml;

pub use xml::{ElementProblem, XmlError};

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Rotation3, SymmetricEigen, Unit, Vector3};
use thiserror::Error;

use super::chain::{BodyInertia, Chain, ChainError, ChainJoint, JointKind, Placement};

/// A joint's limits as the URDF gives them (`None` where it gives none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    /// Position range [rad or m] (`None` for a continuous joint).
    pub position: Option<(f64, f64)>,
    /// Speed limit [rad/s or m/s].
    pub velocity: Option<f64>,
    /// Effort limit [Nm or N].
    pub effort: Option<f64>,
}

/// An arm read from a URDF.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfArm {
    /// The robot's name in the URDF.
    pub robot_name: String,
    /// The dynamics model.
    pub chain: Chain,
    /// Limits per joint, in the chain's order.
    pub limits: Vec<JointLimits>,
    /// Links lumped into a moving body: `(link, joint of the body)`.
    pub lumped: Vec<(String, String)>,
    /// Every link's body (`None`: the fixed base) and its frame in that body's frame.
    pub link_frames: Vec<(String, Option<usize>, Placement)>,
}

/// Why a payload cannot be attached.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PayloadError {
    /// No link of that name.
    #[error("payload: the URDF has no link `{0}`")]
    UnknownLink(String),
    /// The link belongs to the fixed base: a payload there does not move.
    #[error("payload: link `{0}` is fixed to the base, so a payload on it has no effect")]
    OnBase(String),
    /// The mass or inertia is not physical.
    #[error("payload: {0}")]
    Inertia(UrdfProblem),
}

impl UrdfArm {
    /// Attaches a rigid payload to `link`: mass `mass_kg`, centre of mass `com_m` in the link's
    /// frame and inertia `inertia_c` about it (in the link's frame).
    pub fn add_payload(
        &mut self,
        link: &str,
        mass_kg: f64,
        com_m: Vector3<f64>,
        inertia_c: Matrix3<f64>,
    ) -> Result<(), PayloadError> {
        let (_, body, at) = self
            .link_frames
            .iter()
            .find(|(name, _, _)| name == link)
            .ok_or_else(|| PayloadError::UnknownLink(link.to_owned()))?;
        let body = body.ok_or_else(|| PayloadError::OnBase(link.to_owned()))?;
        let tensor = [
            inertia_c[(0, 0)],
            inertia_c[(0, 1)],
            inertia_c[(0, 2)],
            inertia_c[(1, 1)],
            inertia_c[(1, 2)],
            inertia_c[(2, 2)],
        ];
        let payload = link_inertia(&xml::Link {
            name: format!("{link} payload"),
            inertial: Some(xml::Inertial {
                origin: xml::Pose {
                    xyz: com_m.into(),
                    rpy: [0.0; 3],
                },
                mass: mass_kg,
                inertia: tensor,
            }),
        })
        .map_err(PayloadError::Inertia)?
        .ok_or_else(|| {
            PayloadError::Inertia(UrdfProblem::Mass {
                link: link.to_owned(),
                mass: mass_kg,
            })
        })?;
        let mut pi = self.chain.parameters();
        let placed = payload.in_parent(at);
        for (p, add) in pi[10 * body..10 * body + 10].iter_mut().zip(placed.0) {
            *p += add;
        }
        self.chain.set_parameters(&pi);
        Ok(())
    }
}

/// Why a URDF cannot be used.
#[derive(Debug, Error)]
pub enum UrdfError {
    /// The file could not be read.
    #[error("{path}: cannot read the URDF: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The text is not a URDF.
    #[error("{origin}: not a valid URDF: {source}")]
    Parse {
        /// Where the text came from.
        origin: String,
        /// The XML or element problem.
        #[source]
        source: XmlError,
    },
    /// A structural or physical problem, naming the element.
    #[error("{origin}: {problem}")]
    Invalid {
        /// Where the text came from.
        origin: String,
        /// What is wrong.
        problem: UrdfProblem,
    },
}

/// What is wrong in a URDF, naming its element.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum UrdfProblem {
    /// Two links or two joints share a name.
    #[error("{element} `{name}` is defined twice")]
    Duplicate {
        /// `link` or `joint`.
        element: &'static str,
        /// The name.
        name: String,
    },
    /// A joint names a link that does not exist.
    #[error("joint `{joint}`: its {role} link `{link}` is not defined")]
    UnknownLink {
        /// The joint.
        joint: String,
        /// `parent` or `child`.
        role: &'static str,
        /// The missing link.
        link: String,
    },
    /// Not exactly one link without a parent.
    #[error("the links form no tree with one root (links without a parent joint: {roots:?})")]
    Root {
        /// The candidate roots.
        roots: Vec<String>,
    },
    /// A link is the child of two joints.
    #[error("link `{link}` is the child of two joints (`{first}` and `{second}`): a loop")]
    TwoParents {
        /// The link.
        link: String,
        /// One joint.
        first: String,
        /// The other joint.
        second: String,
    },
    /// A link cannot be reached from the root (a loop).
    #[error("link `{link}` is not reachable from the root `{root}`: the joints form a loop")]
    Unreachable {
        /// The link.
        link: String,
        /// The root.
        root: String,
    },
    /// A joint type halc cannot control.
    #[error("joint `{joint}`: type {kind} is not supported (revolute, continuous, prismatic and fixed are)")]
    JointType {
        /// The joint.
        joint: String,
        /// Its type.
        kind: String,
    },
    /// A mimic joint.
    #[error("joint `{joint}`: mimic joints are not supported (remove the mimic or the joint)")]
    Mimic {
        /// The joint.
        joint: String,
    },
    /// A zero or non-finite axis.
    #[error("joint `{joint}`: axis {axis:?} is not a non-zero finite vector")]
    Axis {
        /// The joint.
        joint: String,
        /// The axis as given.
        axis: [f64; 3],
    },
    /// A negative or non-finite mass, or inertia without mass.
    #[error("link `{link}`: mass {mass} must be positive and finite")]
    Mass {
        /// The link.
        link: String,
        /// The mass.
        mass: f64,
    },
    /// An inertia that is not positive definite.
    #[error("link `{link}`: its inertia is not positive definite (principal moments {moments:?})")]
    InertiaNotPositive {
        /// The link.
        link: String,
        /// Principal moments.
        moments: [f64; 3],
    },
    /// Principal moments violating the triangle inequality.
    #[error(
        "link `{link}`: its principal moments {moments:?} violate the triangle inequality (each must \
         be at most the sum of the other two)"
    )]
    Triangle {
        /// The link.
        link: String,
        /// Principal moments.
        moments: [f64; 3],
    },
    /// A moving body with no mass at all.
    #[error(
        "joint `{joint}` moves link `{link}`, which has no inertial (and nothing with mass is fixed \
         to it): add an <inertial> to the link"
    )]
    MissingInertial {
        /// The joint.
        joint: String,
        /// Its child link.
        link: String,
    },
    /// A non-finite number in an origin.
    #[error("{element} `{name}`: its origin has a non-finite value")]
    Origin {
        /// `joint` or `link inertial`.
        element: &'static str,
        /// The name.
        name: String,
    },
    /// The chain is empty or too long.
    #[error("{0}")]
    Chain(ChainError),
}

/// Reads the URDF at `path`, with `gravity` [m/s^2] in the root link's frame.
pub fn load_urdf(path: &Path, gravity: Vector3<f64>) -> Result<UrdfArm, UrdfError> {
    let text = std::fs::read_to_string(path).map_err(|source| UrdfError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_urdf(&text, &path.display().to_string(), gravity)
}

/// [`load_urdf`] of a URDF's text; `origin` names it in errors.
pub fn parse_urdf(text: &str, origin: &str, gravity: Vector3<f64>) -> Result<UrdfArm, UrdfError> {
    let robot = xml::read_robot(text).map_err(|source| UrdfError::Parse {
        origin: origin.to_owned(),
        source,
    })?;
    build(&robot, gravity).map_err(|problem| UrdfError::Invalid {
        origin: origin.to_owned(),
        problem,
    })
}

fn pose(p: &xml::Pose) -> Option<Placement> {
    let (xyz, rpy) = (p.xyz, p.rpy);
    if xyz.iter().chain(rpy.iter()).any(|v| !v.is_finite()) {
        return None;
    }
    Some(Placement {
        rot: *Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).matrix(),
        trans: Vector3::from(xyz),
    })
}

/// A link's inertial in its own frame, `None` if it has none (or an all-zero one: a massless
/// frame).
fn link_inertia(link: &xml::Link) -> Result<Option<BodyInertia>, UrdfProblem> {
    let Some(inertial) = &link.inertial else {
        return Ok(None);
    };
    let [ixx, ixy, ixz, iyy, iyz, izz] = inertial.inertia;
    let m = inertial.mass;
    let tensor = Matrix3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz);
    if m == 0.0 && tensor.iter().all(|v| *v == 0.0) {
        return Ok(None);
    }
    if !(m.is_finite() && m > 0.0) {
        return Err(UrdfProblem::Mass {
            link: link.name.clone(),
            mass: m,
        });
    }
    let at = pose(&inertial.origin).ok_or_else(|| UrdfProblem::Origin {
        element: "link inertial",
        name: link.name.clone(),
    })?;
    if tensor.iter().any(|v| !v.is_finite()) {
        return Err(UrdfProblem::InertiaNotPositive {
            link: link.name.clone(),
            moments: [f64::NAN; 3],
        });
    }
    let eig = SymmetricEigen::new(tensor).eigenvalues;
    let mut moments = [eig[0], eig[1], eig[2]];
    moments.sort_by(f64::total_cmp);
    if moments[0] <= 0.0 {
        return Err(UrdfProblem::InertiaNotPositive {
            link: link.name.clone(),
            moments,
        });
    }
    // Tolerance for inertias written with few digits (e.g. a thin rod's 0 + I = I).
    if moments[2] > (moments[0] + moments[1]) * (1.0 + 1e-9) {
        return Err(UrdfProblem::Triangle {
            link: link.name.clone(),
            moments,
        });
    }
    let i_c = at.rot * tensor * at.rot.transpose();
    Ok(Some(BodyInertia::from_mass_com_inertia(m, &at.trans, &i_c)))
}

fn build(robot: &xml::Robot, gravity: Vector3<f64>) -> Result<UrdfArm, UrdfProblem> {
    let mut links: HashMap<&str, &xml::Link> = HashMap::new();
    for l in &robot.links {
        if links.insert(l.name.as_str(), l).is_some() {
            return Err(UrdfProblem::Duplicate {
                element: "link",
                name: l.name.clone(),
            });
        }
    }
    let mut names = HashSet::new();
    let mut parent_of: HashMap<&str, &str> = HashMap::new();
    let mut children: HashMap<&str, Vec<&xml::Joint>> = HashMap::new();
    for j in &robot.joints {
        if !names.insert(j.name.as_str()) {
            return Err(UrdfProblem::Duplicate {
                element: "joint",
                name: j.name.clone(),
            });
        }
        for (role, link) in [("parent", &j.parent), ("child", &j.child)] {
            if !links.contains_key(link.as_str()) {
                return Err(UrdfProblem::UnknownLink {
                    joint: j.name.clone(),
                    role,
                    link: link.clone(),
                });
            }
        }
        if let Some(first) = parent_of.insert(j.child.as_str(), j.name.as_str()) {
            return Err(UrdfProblem::TwoParents {
                link: j.child.clone(),
                first: first.to_owned(),
                second: j.name.clone(),
            });
        }
        children.entry(j.parent.as_str()).or_default().push(j);
    }
    let roots: Vec<String> = robot
        .links
        .iter()
        .filter(|l| !parent_of.contains_key(l.name.as_str()))
        .map(|l| l.name.clone())
        .collect();
    let [root] = roots.as_slice() else {
        return Err(UrdfProblem::Root { roots });
    };

    let mut walk = Walk {
        links: &links,
        children: &children,
        joints: Vec::new(),
        body_links: Vec::new(),
        limits: Vec::new(),
        lumped: Vec::new(),
        link_frames: Vec::new(),
        visited: HashSet::new(),
    };
    walk.visit(root, None, Placement::identity(), false)?;
    if let Some(l) = robot
        .links
        .iter()
        .find(|l| !walk.visited.contains(l.name.as_str()))
    {
        return Err(UrdfProblem::Unreachable {
            link: l.name.clone(),
            root: root.clone(),
        });
    }
    for (j, link) in walk.joints.iter().zip(&walk.body_links) {
        if j.inertia.mass() <= 0.0 {
            return Err(UrdfProblem::MissingInertial {
                joint: j.name.clone(),
                link: link.clone(),
            });
        }
    }
    let chain = Chain::new(walk.joints, gravity).map_err(UrdfProblem::Chain)?;
    Ok(UrdfArm {
        robot_name: robot.name.clone(),
        chain,
        limits: walk.limits,
        lumped: walk.lumped,
        link_frames: walk.link_frames,
    })
}

/// The depth-first walk from the root that numbers the movable joints.
struct Walk<'a> {
    links: &'a HashMap<&'a str, &'a xml::Link>,
    children: &'a HashMap<&'a str, Vec<&'a xml::Joint>>,
    joints: Vec<ChainJoint>,
    /// The child link of each movable joint.
    body_links: Vec<String>,
    limits: Vec<JointLimits>,
    lumped: Vec<(String, String)>,
    link_frames: Vec<(String, Option<usize>, Placement)>,
    visited: HashSet<&'a str>,
}

impl<'a> Walk<'a> {
    /// Visits `link`, placed at `at` in body `body` (`None`: the base), reached through a fixed
    /// joint when `fixed`.
    fn visit(
        &mut self,
        link: &'a str,
        body: Option<usize>,
        at: Placement,
        fixed: bool,
    ) -> Result<(), UrdfProblem> {
        // Each link has at most one parent joint (checked), so no link is reached twice.
        self.visited.insert(link);
        self.link_frames.push((link.to_owned(), body, at));
        if let (Some(b), Some(inertia)) = (body, link_inertia(self.links[link])?) {
            let joint = &mut self.joints[b];
            joint.inertia = joint.inertia.plus(&inertia.in_parent(&at));
            if fixed {
                self.lumped.push((link.to_owned(), joint.name.clone()));
            }
        }
        let kids = self.children.get(link).cloned().unwrap_or_default();
        for j in kids {
            let origin = pose(&j.origin).ok_or_else(|| UrdfProblem::Origin {
                element: "joint",
                name: j.name.clone(),
            })?;
            let origin = at.then(&origin);
            if j.mimic {
                return Err(UrdfProblem::Mimic {
                    joint: j.name.clone(),
                });
            }
            let (kind, position) = match j.kind.as_str() {
                "fixed" => {
                    self.visit(j.child.as_str(), body, origin, true)?;
                    continue;
                }
                "revolute" => (JointKind::Revolute, Some((j.limit.lower, j.limit.upper))),
                "continuous" => (JointKind::Revolute, None),
                "prismatic" => (JointKind::Prismatic, Some((j.limit.lower, j.limit.upper))),
                other => {
                    return Err(UrdfProblem::JointType {
                        joint: j.name.clone(),
                        kind: other.to_owned(),
                    })
                }
            };
            let axis = Vector3::from(j.axis);
            if !(axis.iter().all(|v| v.is_finite()) && axis.norm() > 0.0) {
                return Err(UrdfProblem::Axis {
                    joint: j.name.clone(),
                    axis: j.axis,
                });
            }
            let positive = |v: f64| (v.is_finite() && v > 0.0).then_some(v);
            self.limits.push(JointLimits {
                position: position.filter(|(lo, hi)| lo < hi),
                velocity: positive(j.limit.velocity),
                effort: positive(j.limit.effort),
            });
            self.joints.push(ChainJoint {
                name: j.name.clone(),
                kind,
                axis: Unit::new_normalize(axis),
                parent: body,
                origin,
                inertia: BodyInertia([0.0; super::chain::BODY_PARAMETERS]),
            });
            self.body_links.push(j.child.clone());
            let index = self.joints.len() - 1;
            self.visit(j.child.as_str(), Some(index), Placement::identity(), false)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LINK: &str = r#"<inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>"#;

    fn urdf(body: &str) -> String {
        format!(r#"<?xml version="1.0"?><robot name="r">{body}</robot>"#)
    }

    fn joint(name: &str, kind: &str, parent: &str, child: &str) -> String {
        format!(
            r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="10" velocity="2"/></joint>"#
        )
    }

    fn problem(text: &str) -> UrdfProblem {
        match parse_urdf(text, "test.urdf", Vector3::new(0.0, 0.0, -9.81)) {
            Err(UrdfError::Invalid { problem, .. }) => problem,
            other => panic!("expected an invalid URDF, got {other:?}"),
        }
    }

    #[test]
    fn a_two_joint_chain_with_a_fixed_tool_lumps_the_tool_into_the_last_body() {
        let text = urdf(&format!(
            r#"<link name="base"/><link name="a">{LINK}</link><link name="b">{LINK}</link><link name="tool">{LINK}</link>{}{}{}"#,
            joint("j1", "revolute", "base", "a"),
            joint("j2", "continuous", "a", "b"),
            joint("tool_fix", "fixed", "b", "tool"),
        ));
        let arm = parse_urdf(&text, "t", Vector3::new(0.0, 0.0, -9.81)).unwrap();
        assert_eq!(arm.chain.dof(), 2);
        assert_eq!(arm.chain.joints()[1].inertia.mass(), 2.0);
        assert_eq!(arm.lumped, vec![("tool".to_owned(), "j2".to_owned())]);
        assert_eq!(arm.limits[0].position, Some((-1.0, 1.0)));
        assert_eq!(arm.limits[1].position, None, "continuous");
    }

    #[test]
    fn bad_urdfs_are_refused_naming_the_element() {
        let base = r#"<link name="base"/>"#;
        let cases: Vec<(String, &str)> = vec![
            (
                urdf(&format!(
                    r#"{base}<link name="a"/>{}"#,
                    joint("j1", "revolute", "base", "a")
                )),
                "joint `j1` moves link `a`, which has no inertial",
            ),
            (
                urdf(&format!(
                    r#"{base}<link name="a"><inertial><mass value="-1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>{}"#,
                    joint("j1", "revolute", "base", "a")
                )),
                "link `a`: mass -1 must be positive",
            ),
            (
                urdf(&format!(
                    r#"{base}<link name="a"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="-0.1" iyz="0" izz="0.1"/></inertial></link>{}"#,
                    joint("j1", "revolute", "base", "a")
                )),
                "link `a`: its inertia is not positive definite",
            ),
            (
                urdf(&format!(
                    r#"{base}<link name="a"><inertial><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.5"/></inertial></link>{}"#,
                    joint("j1", "revolute", "base", "a")
                )),
                "violate the triangle inequality",
            ),
            (
                urdf(&format!(
                    r#"{base}<link name="a">{LINK}</link>{}"#,
                    joint("j1", "floating", "base", "a")
                )),
                "joint `j1`: type floating is not supported",
            ),
            (
                urdf(&format!(
                    r#"{base}<link name="a">{LINK}</link>{}"#,
                    joint("j1", "revolute", "base", "nowhere")
                )),
                "joint `j1`: its child link `nowhere` is not defined",
            ),
            (
                urdf(&format!(
                    r#"{base}<link name="a">{LINK}</link><link name="b">{LINK}</link>{}{}{}"#,
                    joint("j1", "revolute", "base", "a"),
                    joint("j2", "revolute", "a", "b"),
                    joint("j3", "revolute", "b", "a"),
                )),
                "link `a` is the child of two joints (`j1` and `j3`): a loop",
            ),
            (
                urdf(&format!(
                    r#"{base}<link name="a">{LINK}</link><link name="b">{LINK}</link>{}{}"#,
                    joint("j1", "revolute", "a", "b"),
                    joint("j2", "revolute", "b", "a"),
                )),
                "link `a` is not reachable from the root `base`: the joints form a loop",
            ),
            (
                urdf(&format!(
                    r#"{base}<link name="a">{LINK}</link><link name="a">{LINK}</link>{}"#,
                    joint("j1", "revolute", "base", "a")
                )),
                "link `a` is defined twice",
            ),
        ];
        for (text, expected) in cases {
            let p = problem(&text).to_string();
            assert!(p.contains(expected), "{p:?} should contain {expected:?}");
        }
        let err = parse_urdf("<robot", "broken.urdf", Vector3::zeros()).unwrap_err();
        assert!(
            err.to_string().starts_with("broken.urdf: not a valid URDF"),
            "{err}"
        );
    }
}
