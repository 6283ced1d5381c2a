//! A [`Chain`] from a URDF: the movable joints (revolute, continuous, prismatic) in depth-first
//! order from the root (joints in file order at each link; the order Pinocchio uses for serial
//! chains); links on fixed joints lumped into the moving body before them (links fixed to the
//! root belong to the base and are dropped); visual and collision geometry ignored. The XML is
//! read with roxmltree ([`xml`]), so every problem names its element and line.
//!
//! [`UrdfOptions`] may select a subset of the movable joints (`[robot] joints`): the chain is
//! then the selected joints, still in depth-first order (not the order of the list), and every
//! other movable joint is a fixed joint at its held position (default 0), its motion at that
//! position part of the placement of what it carries.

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

/// Which movable joints form the chain, and where the others are held.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UrdfOptions {
    /// The controlled joints (`None`: every movable joint). The chain keeps the URDF's
    /// depth-first order whatever the order of this list.
    pub joints: Option<Vec<String>>,
    /// Positions [rad or m] of movable joints left out of `joints` (unlisted ones: 0).
    pub held: Vec<(String, f64)>,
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
    /// A selected joint that is not a movable joint of the URDF.
    #[error("joints: `{joint}` is not a movable joint of the URDF (movable joints: {})", movable.join(", "))]
    UnknownJoint {
        /// The name given.
        joint: String,
        /// The movable joints, in file order.
        movable: Vec<String>,
    },
    /// An empty selection.
    #[error("joints: the list is empty (select at least one movable joint)")]
    NoJointSelected,
    /// A joint selected twice.
    #[error("joints: `{joint}` is selected twice")]
    SelectedTwice {
        /// The joint.
        joint: String,
    },
    /// A held position for a joint that is not a movable joint.
    #[error("held position for `{joint}`: not a movable joint of the URDF (movable joints: {})", movable.join(", "))]
    HeldUnknown {
        /// The name given.
        joint: String,
        /// The movable joints, in file order.
        movable: Vec<String>,
    },
    /// A held position for a joint that is controlled.
    #[error(
        "held position for `{joint}`: the joint is selected (controlled), so it cannot be held"
    )]
    HeldSelected {
        /// The joint.
        joint: String,
    },
    /// Two held positions for one joint.
    #[error("held position for `{joint}` is given twice")]
    HeldTwice {
        /// The joint.
        joint: String,
    },
    /// A held position outside the joint's limits (or not finite).
    #[error(
        "held position {position}{} of `{joint}` is outside its limits [{lower}, {upper}]{}",
        if *default { " (the default)" } else { "" },
        if *default { ": give it a held position within them" } else { "" }
    )]
    HeldOutsideLimits {
        /// The joint.
        joint: String,
        /// The position.
        position: f64,
        /// Whether it is the default (0), not given.
        default: bool,
        /// The lower limit (-inf for a continuous joint).
        lower: f64,
        /// The upper limit (inf for a continuous joint).
        upper: f64,
    },
    /// The chain is empty or too long.
    #[error("{0}")]
    Chain(ChainError),
}

/// Reads the URDF at `path`, with `gravity` [m/s^2] in the root link's frame.
pub fn load_urdf(path: &Path, gravity: Vector3<f64>) -> Result<UrdfArm, UrdfError> {
    load_urdf_with(path, gravity, &UrdfOptions::default())
}

/// [`load_urdf`] with a joint subset and held positions.
pub fn load_urdf_with(
    path: &Path,
    gravity: Vector3<f64>,
    options: &UrdfOptions,
) -> Result<UrdfArm, UrdfError> {
    let text = std::fs::read_to_string(path).map_err(|source| UrdfError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_urdf_with(&text, &path.display().to_string(), gravity, options)
}

/// [`load_urdf`] of a URDF's text; `origin` names it in errors.
pub fn parse_urdf(text: &str, origin: &str, gravity: Vector3<f64>) -> Result<UrdfArm, UrdfError> {
    parse_urdf_with(text, origin, gravity, &UrdfOptions::default())
}

/// [`parse_urdf`] with a joint subset and held positions.
pub fn parse_urdf_with(
    text: &str,
    origin: &str,
    gravity: Vector3<f64>,
    options: &UrdfOptions,
) -> Result<UrdfArm, UrdfError> {
    let robot = xml::read_robot(text).map_err(|source| UrdfError::Parse {
        origin: origin.to_owned(),
        source,
    })?;
    build(&robot, gravity, options).map_err(|problem| UrdfError::Invalid {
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

fn is_movable(kind: &str) -> bool {
    matches!(kind, "revolute" | "continuous" | "prismatic")
}

/// The held position of every movable joint that `options` leaves out of the chain.
fn held_positions<'a>(
    robot: &'a xml::Robot,
    options: &UrdfOptions,
) -> Result<HashMap<&'a str, f64>, UrdfProblem> {
    let movable: Vec<&xml::Joint> = robot
        .joints
        .iter()
        .filter(|j| is_movable(&j.kind))
        .collect();
    let movable_names = || movable.iter().map(|j| j.name.clone()).collect::<Vec<_>>();
    let selected: HashSet<&str> = match &options.joints {
        None => movable.iter().map(|j| j.name.as_str()).collect(),
        Some(list) => {
            if list.is_empty() {
                return Err(UrdfProblem::NoJointSelected);
            }
            let mut selected = HashSet::new();
            for name in list {
                if !movable.iter().any(|j| j.name == *name) {
                    return Err(UrdfProblem::UnknownJoint {
                        joint: name.clone(),
                        movable: movable_names(),
                    });
                }
                if !selected.insert(name.as_str()) {
                    return Err(UrdfProblem::SelectedTwice {
                        joint: name.clone(),
                    });
                }
            }
            selected
        }
    };
    let mut held: HashMap<&str, f64> = movable
        .iter()
        .filter(|j| !selected.contains(j.name.as_str()))
        .map(|j| (j.name.as_str(), 0.0))
        .collect();
    let mut given = HashSet::new();
    for (name, position) in &options.held {
        let Some(joint) = movable.iter().find(|j| j.name == *name) else {
            return Err(UrdfProblem::HeldUnknown {
                joint: name.clone(),
                movable: movable_names(),
            });
        };
        if selected.contains(name.as_str()) {
            return Err(UrdfProblem::HeldSelected {
                joint: name.clone(),
            });
        }
        if !given.insert(name.as_str()) {
            return Err(UrdfProblem::HeldTwice {
                joint: name.clone(),
            });
        }
        held.insert(joint.name.as_str(), *position);
    }
    // Every held position, the default 0 included, within the joint's limits (none for a
    // continuous joint or an empty range, as the chain reports them).
    for joint in &movable {
        let Some(&position) = held.get(joint.name.as_str()) else {
            continue;
        };
        let (lower, upper) = match (joint.kind.as_str(), joint.limit) {
            ("continuous", _) => (f64::NEG_INFINITY, f64::INFINITY),
            (_, l) if l.lower < l.upper => (l.lower, l.upper),
            _ => (f64::NEG_INFINITY, f64::INFINITY),
        };
        if !(position.is_finite() && lower <= position && position <= upper) {
            return Err(UrdfProblem::HeldOutsideLimits {
                joint: joint.name.clone(),
                position,
                default: !given.contains(joint.name.as_str()),
                lower,
                upper,
            });
        }
    }
    Ok(held)
}

/// A joint's motion at position `q` (rotation about or translation along `axis`).
fn joint_motion(kind: JointKind, axis: &Unit<Vector3<f64>>, q: f64) -> Placement {
    match kind {
        JointKind::Revolute => Placement {
            rot: *Rotation3::from_axis_angle(axis, q).matrix(),
            trans: Vector3::zeros(),
        },
        JointKind::Prismatic => Placement {
            rot: Matrix3::identity(),
            trans: axis.into_inner() * q,
        },
    }
}

fn build(
    robot: &xml::Robot,
    gravity: Vector3<f64>,
    options: &UrdfOptions,
) -> Result<UrdfArm, UrdfProblem> {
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
    let held = held_positions(robot, options)?;

    let mut walk = Walk {
        links: &links,
        children: &children,
        joints: Vec::new(),
        body_links: Vec::new(),
        limits: Vec::new(),
        lumped: Vec::new(),
        link_frames: Vec::new(),
        visited: HashSet::new(),
        held: &held,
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
    /// Movable joints outside the chain, with their positions.
    held: &'a HashMap<&'a str, f64>,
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
            let axis = Unit::new_normalize(axis);
            if let Some(&q) = self.held.get(j.name.as_str()) {
                let placed = origin.then(&joint_motion(kind, &axis, q));
                self.visit(j.child.as_str(), body, placed, true)?;
                continue;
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
                axis,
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

    fn three_joints(third_kind: &str) -> String {
        urdf(&format!(
            r#"<link name="base"/><link name="a">{LINK}</link><link name="b"><inertial><origin xyz="0.3 0.1 0" rpy="0 0 0"/><mass value="2"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.25"/></inertial></link><link name="c">{LINK}</link>{}<joint name="j2" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0 0.5" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="10" velocity="2"/></joint><joint name="j3" type="{third_kind}"><parent link="b"/><child link="c"/><origin xyz="0.4 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="2"/></joint>"#,
            joint("j1", "revolute", "base", "a"),
        ))
    }

    fn with(text: &str, options: &UrdfOptions) -> Result<UrdfArm, UrdfError> {
        parse_urdf_with(text, "t", Vector3::new(0.0, 0.0, -9.81), options)
    }

    fn close(a: &[f64], b: &[f64]) {
        assert_eq!(a.len(), b.len());
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= 1e-12, "[{i}]: {x} vs {y}");
        }
    }

    #[test]
    fn a_subset_keeps_the_depth_first_order_and_lumps_held_joints_at_their_position() {
        let text = three_joints("revolute");
        let options = UrdfOptions {
            joints: Some(vec!["j3".into(), "j1".into()]),
            held: vec![("j2".into(), 0.7)],
        };
        let arm = with(&text, &options).unwrap();
        let names: Vec<&str> = arm.chain.joints().iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["j1", "j3"], "depth-first, not the list's order");
        assert_eq!(arm.chain.joints()[1].parent, Some(0));
        assert_eq!(arm.lumped, vec![("b".to_owned(), "j1".to_owned())]);
        assert_eq!(arm.limits.len(), 2);
        // The same arm with j2 written as a fixed joint rotated by 0.7 about its x axis.
        let fixed = text.replace(
            r#"<joint name="j2" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0 0.5" rpy="0 0 0"/>"#,
            r#"<joint name="j2" type="fixed"><parent link="a"/><child link="b"/><origin xyz="0 0 0.5" rpy="0.7 0 0"/>"#,
        );
        assert_ne!(fixed, text);
        let reference = with(&fixed, &UrdfOptions::default()).unwrap();
        assert_eq!(reference.chain.dof(), 2);
        close(&arm.chain.parameters(), &reference.chain.parameters());
        let (o, r) = (
            &arm.chain.joints()[1].origin,
            &reference.chain.joints()[1].origin,
        );
        close(o.rot.as_slice(), r.rot.as_slice());
        close(o.trans.as_slice(), r.trans.as_slice());
        // Held at 0 by default: the placement is the joint's origin.
        let at_zero = with(
            &text,
            &UrdfOptions {
                joints: Some(vec!["j1".into(), "j3".into()]),
                held: vec![],
            },
        )
        .unwrap();
        let unrotated = with(
            &fixed.replace(r#"rpy="0.7 0 0""#, r#"rpy="0 0 0""#),
            &UrdfOptions::default(),
        )
        .unwrap();
        close(&at_zero.chain.parameters(), &unrotated.chain.parameters());
    }

    #[test]
    fn a_held_prismatic_joint_translates_what_it_carries() {
        let text = three_joints("prismatic");
        let held = |q: f64| {
            with(
                &text,
                &UrdfOptions {
                    joints: Some(vec!["j1".into(), "j2".into()]),
                    held: vec![("j3".into(), q)],
                },
            )
            .unwrap()
        };
        let (at0, at1) = (held(0.0), held(0.5));
        // Link c (1 kg) moves 0.5 m along y of b's frame: the first moment of j2's body changes
        // by exactly 1 kg * 0.5 m along y.
        let (p0, p1) = (at0.chain.parameters(), at1.chain.parameters());
        assert!((p1[10] - p0[10]).abs() < 1e-15, "mass unchanged");
        assert!(
            (p1[12] - p0[12] - 0.5).abs() < 1e-12,
            "{} {}",
            p0[12],
            p1[12]
        );
        assert_eq!(at1.lumped, vec![("c".to_owned(), "j2".to_owned())]);
    }

    #[test]
    fn bad_subsets_and_held_positions_are_refused_naming_the_joint() {
        let text = three_joints("continuous");
        let opts = |joints: Option<&[&str]>, held: &[(&str, f64)]| UrdfOptions {
            joints: joints.map(|j| j.iter().map(|s| s.to_string()).collect()),
            held: held.iter().map(|(n, q)| (n.to_string(), *q)).collect(),
        };
        let cases = [
            (
                opts(Some(&["j1", "j9"]), &[]),
                "joints: `j9` is not a movable joint of the URDF (movable joints: j1, j2, j3)",
            ),
            (
                opts(Some(&["j1", "j1"]), &[]),
                "joints: `j1` is selected twice",
            ),
            (
                opts(Some(&["j1"]), &[("j1", 0.0)]),
                "held position for `j1`: the joint is selected",
            ),
            (
                opts(None, &[("j2", 0.0)]),
                "held position for `j2`: the joint is selected",
            ),
            (
                opts(Some(&["j1"]), &[("nope", 0.0)]),
                "held position for `nope`: not a movable joint of the URDF (movable joints: j1, j2, j3)",
            ),
            (
                opts(Some(&["j1"]), &[("j2", 1.5)]),
                "held position 1.5 of `j2` is outside its limits [-1, 1]",
            ),
            (
                opts(Some(&["j1"]), &[("j2", f64::NAN)]),
                "held position NaN of `j2` is outside its limits",
            ),
            (
                opts(Some(&["j1"]), &[("j2", 0.1), ("j2", 0.2)]),
                "held position for `j2` is given twice",
            ),
            (opts(Some(&[]), &[]), "joints: the list is empty"),
        ];
        for (options, expected) in cases {
            let err = with(&text, &options).unwrap_err().to_string();
            assert!(
                err.contains(expected),
                "{err:?} should contain {expected:?}"
            );
        }
        // The default 0 must be within the limits too.
        let shifted = three_joints("revolute").replace(
            r#"<axis xyz="0 1 0"/><limit lower="-1" upper="1""#,
            r#"<axis xyz="0 1 0"/><limit lower="0.5" upper="1""#,
        );
        let err = with(&shifted, &opts(Some(&["j1", "j2"]), &[]))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("held position 0 (the default) of `j3` is outside its limits [0.5, 1]: give it a held position"),
            "{err}"
        );
        assert!(with(&shifted, &opts(Some(&["j1", "j2"]), &[("j3", 0.75)])).is_ok());
        // A continuous joint has no limits to be outside of.
        let arm = with(&text, &opts(Some(&["j1", "j2"]), &[("j3", 10.0)])).unwrap();
        assert_eq!(arm.chain.dof(), 2);
    }
}
