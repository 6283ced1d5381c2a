//! The URDF elements halc reads, from the XML (roxmltree): links with their inertials, joints
//! with type, parent, child, origin, axis, limits and mimic. Geometry, materials, transmissions
//! and unknown elements are ignored. Every problem names the element and its line.

use roxmltree::{Document, Node};

/// A position and orientation (`<origin xyz rpy>`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct Pose {
    pub xyz: [f64; 3],
    pub rpy: [f64; 3],
}

/// `<inertial>`: mass, centre-of-mass frame and the inertia about the centre of mass in it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Inertial {
    pub origin: Pose,
    pub mass: f64,
    /// `ixx, ixy, ixz, iyy, iyz, izz`.
    pub inertia: [f64; 6],
}

/// `<link>`.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Link {
    pub name: String,
    pub inertial: Option<Inertial>,
}

/// `<limit>` (absent attributes are 0, as in URDF).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct Limit {
    pub lower: f64,
    pub upper: f64,
    pub effort: f64,
    pub velocity: f64,
}

/// `<joint>`.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Joint {
    pub name: String,
    /// `revolute`, `continuous`, `prismatic`, `fixed`, `floating`, `planar`, ...
    pub kind: String,
    pub parent: String,
    pub child: String,
    pub origin: Pose,
    pub axis: [f64; 3],
    pub limit: Limit,
    pub mimic: bool,
}

/// `<robot>`.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Robot {
    pub name: String,
    pub links: Vec<Link>,
    pub joints: Vec<Joint>,
}

/// A problem with one element: `line N: <joint name="j1"> ...: what`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: {element}: {what}")]
pub struct ElementProblem {
    /// 1-based line of the element.
    pub line: u32,
    /// The element, e.g. `<joint name="j1"> <origin>`.
    pub element: String,
    /// What is wrong.
    pub what: String,
}

/// Why a text is not a URDF halc can read.
#[derive(Debug, thiserror::Error)]
pub enum XmlError {
    /// Not well-formed XML.
    #[error("{0}")]
    Xml(#[from] roxmltree::Error),
    /// Well-formed, but an element is missing or malformed.
    #[error("{0}")]
    Element(ElementProblem),
}

struct Reader<'a, 'input> {
    doc: &'a Document<'input>,
}

impl<'a, 'input> Reader<'a, 'input> {
    fn problem(&self, node: Node, element: &str, what: impl Into<String>) -> XmlError {
        XmlError::Element(ElementProblem {
            line: self.doc.text_pos_at(node.range().start).row,
            element: element.to_owned(),
            what: what.into(),
        })
    }

    fn attr(&self, node: Node<'a, 'input>, element: &str, name: &str) -> Result<&'a str, XmlError> {
        node.attribute(name)
            .ok_or_else(|| self.problem(node, element, format!("missing attribute `{name}`")))
    }

    fn number(&self, node: Node, element: &str, name: &str, text: &str) -> Result<f64, XmlError> {
        text.trim().parse::<f64>().map_err(|_| {
            self.problem(
                node,
                element,
                format!("`{name}` = {text:?} is not a number"),
            )
        })
    }

    /// An optional numeric attribute (absent: `default`).
    fn number_or(
        &self,
        node: Node,
        element: &str,
        name: &str,
        default: f64,
    ) -> Result<f64, XmlError> {
        match node.attribute(name) {
            Some(t) => self.number(node, element, name, t),
            None => Ok(default),
        }
    }

    /// A 3-vector attribute (`"x y z"`; absent: `default`).
    fn vec3(
        &self,
        node: Node,
        element: &str,
        name: &str,
        default: [f64; 3],
    ) -> Result<[f64; 3], XmlError> {
        let Some(text) = node.attribute(name) else {
            return Ok(default);
        };
        let parts: Vec<&str> = text.split_whitespace().collect();
        if parts.len() != 3 {
            return Err(self.problem(
                node,
                element,
                format!("`{name}` = {text:?} must have 3 numbers"),
            ));
        }
        let mut v = [0.0; 3];
        for (slot, p) in v.iter_mut().zip(parts) {
            *slot = self.number(node, element, name, p)?;
        }
        Ok(v)
    }

    fn pose(&self, parent: Node, element: &str) -> Result<Pose, XmlError> {
        match child(parent, "origin") {
            None => Ok(Pose::default()),
            Some(o) => {
                let element = format!("{element} <origin>");
                Ok(Pose {
                    xyz: self.vec3(o, &element, "xyz", [0.0; 3])?,
                    rpy: self.vec3(o, &element, "rpy", [0.0; 3])?,
                })
            }
        }
    }

    fn link(&self, node: Node<'a, 'input>) -> Result<Link, XmlError> {
        let name = self.attr(node, "<link>", "name")?.to_owned();
        let element = format!("<link name=\"{name}\">");
        let inertial = match child(node, "inertial") {
            None => None,
            Some(i) => {
                let element = format!("{element} <inertial>");
                let mass =
                    child(i, "mass").ok_or_else(|| self.problem(i, &element, "missing <mass>"))?;
                let mass = self.number(
                    mass,
                    &element,
                    "mass value",
                    self.attr(mass, &element, "value")?,
                )?;
                let t = child(i, "inertia")
                    .ok_or_else(|| self.problem(i, &element, "missing <inertia>"))?;
                let mut inertia = [0.0; 6];
                for (slot, n) in inertia
                    .iter_mut()
                    .zip(["ixx", "ixy", "ixz", "iyy", "iyz", "izz"])
                {
                    *slot = self.number_or(t, &format!("{element} <inertia>"), n, 0.0)?;
                }
                Some(Inertial {
                    origin: self.pose(i, &element)?,
                    mass,
                    inertia,
                })
            }
        };
        Ok(Link { name, inertial })
    }

    fn joint(&self, node: Node<'a, 'input>) -> Result<Joint, XmlError> {
        let name = self.attr(node, "<joint>", "name")?.to_owned();
        let element = format!("<joint name=\"{name}\">");
        let kind = self.attr(node, &element, "type")?.to_owned();
        let link_of = |role: &str| -> Result<String, XmlError> {
            let n = child(node, role)
                .ok_or_else(|| self.problem(node, &element, format!("missing <{role}>")))?;
            Ok(self
                .attr(n, &format!("{element} <{role}>"), "link")?
                .to_owned())
        };
        let (parent, child_link) = (link_of("parent")?, link_of("child")?);
        let axis = match child(node, "axis") {
            Some(a) => self.vec3(a, &format!("{element} <axis>"), "xyz", [1.0, 0.0, 0.0])?,
            None => [1.0, 0.0, 0.0],
        };
        let limit = match child(node, "limit") {
            None => Limit::default(),
            Some(l) => {
                let e = format!("{element} <limit>");
                Limit {
                    lower: self.number_or(l, &e, "lower", 0.0)?,
                    upper: self.number_or(l, &e, "upper", 0.0)?,
                    effort: self.number_or(l, &e, "effort", 0.0)?,
                    velocity: self.number_or(l, &e, "velocity", 0.0)?,
                }
            }
        };
        Ok(Joint {
            origin: self.pose(node, &element)?,
            name,
            kind,
            parent,
            child: child_link,
            axis,
            limit,
            mimic: child(node, "mimic").is_some(),
        })
    }
}

fn child<'a, 'input>(node: Node<'a, 'input>, name: &str) -> Option<Node<'a, 'input>> {
    node.children()
        .find(|c| c.is_element() && c.tag_name().name() == name)
}

/// Reads the links and joints of the `<robot>` in `text`.
pub(super) fn read_robot(text: &str) -> Result<Robot, XmlError> {
    let doc = Document::parse(text)?;
    let r = Reader { doc: &doc };
    let root = doc.root_element();
    if root.tag_name().name() != "robot" {
        return Err(r.problem(
            root,
            &format!("<{}>", root.tag_name().name()),
            "the root element must be <robot>",
        ));
    }
    let name = root.attribute("name").unwrap_or_default().to_owned();
    let mut links = Vec::new();
    let mut joints = Vec::new();
    for node in root.children().filter(Node::is_element) {
        match node.tag_name().name() {
            "link" => links.push(r.link(node)?),
            "joint" => joints.push(r.joint(node)?),
            _ => {}
        }
    }
    Ok(Robot {
        name,
        links,
        joints,
    })
}
