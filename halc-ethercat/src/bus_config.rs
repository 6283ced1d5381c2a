//! The bridge's bus configuration (`--bus FILE`, TOML): the network interface, the ring's
//! timing and one `[[joint]]` per arm joint saying which SubDevice drives it and how its units
//! scale. Validated whole before the bus is touched; every error names the key.

use std::path::{Path, PathBuf};

use serde::Deserialize;

/// How the drives take their outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SyncMode {
    /// Free run (0x1C32:01 = 0): a drive applies the outputs of a frame when it passes.
    FreeRun,
    /// Distributed clocks, SYNC0 at the loop period (0x1C32:01 = 2): outputs take effect and
    /// inputs are latched at the pulse.
    DcSync0,
}

/// Which SubDevice drives a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SubDeviceAddress {
    /// Position in the ring, 0 = the first after the MainDevice.
    Position(u16),
    /// Configured station alias (0x0012, from the SII).
    Alias(u16),
}

/// One joint's drive and its scaling.
#[derive(Debug, Clone, PartialEq)]
pub struct JointDrive {
    /// The SubDevice.
    pub address: SubDeviceAddress,
    /// Encoder counts per motor revolution (0x6064 units).
    pub counts_per_rev: f64,
    /// Motor revolutions per joint revolution.
    pub gear_ratio: f64,
    /// Joint angle at position count 0 [rad].
    pub offset_rad: f64,
    /// The rated torque 0x6076 the drive must report [mNm]; absent: whatever it reports.
    pub rated_torque_mnm: Option<u32>,
}

/// The whole bus configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct BusConfig {
    /// Network interface of the ring (e.g. `enp3s0`).
    pub interface: String,
    /// Free run or DC SYNC0.
    pub sync: SyncMode,
    /// Process data watchdog of every SubDevice [ms]: a bridge that stops exchanging turns
    /// torque off at the drives after this long.
    pub pdo_watchdog_ms: u32,
    /// Longest wait for the answer of one cyclic exchange [us]; a later answer is a lost frame.
    pub exchange_timeout_us: u32,
    /// No good exchange for this long is a link fault [ms].
    pub link_loss_ms: u32,
    /// Discovery, SDO transfers and AL state changes at start-up [ms] each.
    pub startup_timeout_ms: u32,
    /// Longest wait for all drives to reach Operation enabled, or to clear a fault [ms].
    pub enable_timeout_ms: u32,
    /// One per arm joint, in joint order.
    pub joints: Vec<JointDrive>,
}

/// Why a bus configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum BusConfigError {
    /// The file could not be read.
    #[error("cannot read bus config {}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Not valid TOML or a key of the wrong type / unknown.
    #[error("{origin}: {message}")]
    Parse {
        /// File name.
        origin: String,
        /// toml's message (names the key and the line).
        message: String,
    },
    /// A value out of range.
    #[error("{origin}: {key}: {why}")]
    Value {
        /// File name.
        origin: String,
        /// The key, e.g. `joint[1].gear_ratio`.
        key: String,
        /// What is wrong.
        why: String,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    ethercat: RawBus,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBus {
    interface: String,
    #[serde(default = "default_sync")]
    sync: SyncMode,
    #[serde(default = "default_pdo_watchdog_ms")]
    pdo_watchdog_ms: u32,
    #[serde(default = "default_exchange_timeout_us")]
    exchange_timeout_us: u32,
    #[serde(default = "default_link_loss_ms")]
    link_loss_ms: u32,
    #[serde(default = "default_startup_timeout_ms")]
    startup_timeout_ms: u32,
    #[serde(default = "default_enable_timeout_ms")]
    enable_timeout_ms: u32,
    joint: Vec<RawJoint>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJoint {
    position: Option<u16>,
    alias: Option<u16>,
    counts_per_rev: f64,
    #[serde(default = "one")]
    gear_ratio: f64,
    #[serde(default)]
    offset_rad: f64,
    rated_torque_mnm: Option<u32>,
}

fn default_sync() -> SyncMode {
    SyncMode::FreeRun
}
fn default_pdo_watchdog_ms() -> u32 {
    100
}
fn default_exchange_timeout_us() -> u32 {
    800
}
fn default_link_loss_ms() -> u32 {
    50
}
fn default_startup_timeout_ms() -> u32 {
    5000
}
fn default_enable_timeout_ms() -> u32 {
    500
}
fn one() -> f64 {
    1.0
}

impl BusConfig {
    /// Reads and validates `path`.
    pub fn load(path: &Path) -> Result<Self, BusConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| BusConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses and validates `text`; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, BusConfigError> {
        let raw: RawFile = toml::from_str(text).map_err(|e| BusConfigError::Parse {
            origin: origin.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        let bus = raw.ethercat;
        let bad = |key: &str, why: String| BusConfigError::Value {
            origin: origin.to_owned(),
            key: key.to_owned(),
            why,
        };
        if bus.interface.is_empty() || bus.interface.len() > 15 || bus.interface.contains('/') {
            return Err(bad(
                "ethercat.interface",
                format!(
                    "{:?} is not a network interface name (1 to 15 characters, no '/')",
                    bus.interface
                ),
            ));
        }
        // The ESC watchdog counts 100 us steps in 16 bits: 1 to 6553 ms.
        if !(1..=6553).contains(&bus.pdo_watchdog_ms) {
            return Err(bad(
                "ethercat.pdo_watchdog_ms",
                format!("{} is outside 1..=6553", bus.pdo_watchdog_ms),
            ));
        }
        if !(100..=100_000).contains(&bus.exchange_timeout_us) {
            return Err(bad(
                "ethercat.exchange_timeout_us",
                format!("{} is outside 100..=100000", bus.exchange_timeout_us),
            ));
        }
        if bus.link_loss_ms == 0 || bus.link_loss_ms >= bus.pdo_watchdog_ms.max(2) * 10 {
            return Err(bad(
                "ethercat.link_loss_ms",
                format!(
                    "{} must be at least 1 and well below 10 x pdo_watchdog_ms",
                    bus.link_loss_ms
                ),
            ));
        }
        for (key, v) in [
            ("ethercat.startup_timeout_ms", bus.startup_timeout_ms),
            ("ethercat.enable_timeout_ms", bus.enable_timeout_ms),
        ] {
            if !(1..=600_000).contains(&v) {
                return Err(bad(key, format!("{v} is outside 1..=600000")));
            }
        }
        if bus.joint.is_empty() || bus.joint.len() > halc::contract::MAX_DOF {
            return Err(bad(
                "ethercat.joint",
                format!(
                    "{} joints; 1 to {} are supported",
                    bus.joint.len(),
                    halc::contract::MAX_DOF
                ),
            ));
        }
        let mut joints = Vec::with_capacity(bus.joint.len());
        for (i, j) in bus.joint.iter().enumerate() {
            let key = |k: &str| format!("ethercat.joint[{i}].{k}");
            let address = match (j.position, j.alias) {
                (Some(p), None) => SubDeviceAddress::Position(p),
                (None, Some(a)) if a != 0 => SubDeviceAddress::Alias(a),
                (None, Some(_)) => {
                    return Err(bad(
                        &key("alias"),
                        "0 is no alias (a SubDevice without one reads 0)".into(),
                    ))
                }
                _ => {
                    return Err(bad(
                        &format!("ethercat.joint[{i}]"),
                        "give exactly one of position and alias".into(),
                    ))
                }
            };
            if joints.iter().any(|o: &JointDrive| o.address == address) {
                return Err(bad(
                    &format!("ethercat.joint[{i}]"),
                    format!("{address} drives an earlier joint too"),
                ));
            }
            if !(j.counts_per_rev.is_finite() && j.counts_per_rev >= 1.0) {
                return Err(bad(
                    &key("counts_per_rev"),
                    format!("{} must be finite and at least 1", j.counts_per_rev),
                ));
            }
            if !(j.gear_ratio.is_finite()
                && j.gear_ratio.abs() >= 1e-3
                && j.gear_ratio.abs() <= 1e6)
            {
                return Err(bad(
                    &key("gear_ratio"),
                    format!(
                        "{} must be finite with 1e-3 <= |ratio| <= 1e6 (negative: reversed)",
                        j.gear_ratio
                    ),
                ));
            }
            if !(j.offset_rad.is_finite() && j.offset_rad.abs() <= 100.0) {
                return Err(bad(
                    &key("offset_rad"),
                    format!("{} must be finite and at most 100 rad", j.offset_rad),
                ));
            }
            if j.rated_torque_mnm == Some(0) {
                return Err(bad(&key("rated_torque_mnm"), "must be above 0".into()));
            }
            joints.push(JointDrive {
                address,
                counts_per_rev: j.counts_per_rev,
                gear_ratio: j.gear_ratio,
                offset_rad: j.offset_rad,
                rated_torque_mnm: j.rated_torque_mnm,
            });
        }
        Ok(Self {
            interface: bus.interface,
            sync: bus.sync,
            pdo_watchdog_ms: bus.pdo_watchdog_ms,
            exchange_timeout_us: bus.exchange_timeout_us,
            link_loss_ms: bus.link_loss_ms,
            startup_timeout_ms: bus.startup_timeout_ms,
            enable_timeout_ms: bus.enable_timeout_ms,
            joints,
        })
    }
}

impl std::fmt::Display for SubDeviceAddress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Position(p) => write!(f, "SubDevice at position {p}"),
            Self::Alias(a) => write!(f, "SubDevice with alias {a:#06x}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[ethercat]
interface = "ecm0"
sync = "dc-sync0"
[[ethercat.joint]]
position = 0
counts_per_rev = 131072
[[ethercat.joint]]
alias = 0x1234
counts_per_rev = 1048576
gear_ratio = 100.0
offset_rad = -1.5
rated_torque_mnm = 640
"#;

    #[test]
    fn a_good_file_gives_every_value_and_the_defaults() {
        let c = BusConfig::parse(GOOD, "bus.toml").unwrap();
        assert_eq!(c.interface, "ecm0");
        assert_eq!(c.sync, SyncMode::DcSync0);
        assert_eq!(
            (c.pdo_watchdog_ms, c.exchange_timeout_us, c.link_loss_ms),
            (100, 800, 50)
        );
        assert_eq!(c.joints[0].address, SubDeviceAddress::Position(0));
        assert_eq!(c.joints[0].gear_ratio, 1.0);
        assert_eq!(c.joints[1].address, SubDeviceAddress::Alias(0x1234));
        assert_eq!(c.joints[1].rated_torque_mnm, Some(640));
        assert_eq!(c.joints[1].offset_rad, -1.5);
    }

    fn error_of(edit: (&str, &str)) -> String {
        BusConfig::parse(&GOOD.replace(edit.0, edit.1), "bus.toml")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn bad_values_are_refused_naming_the_key() {
        for (edit, needle) in [
            (
                ("position = 0", "position = 0\nalias = 3"),
                "ethercat.joint[0]: give exactly one",
            ),
            (
                ("alias = 0x1234", "position = 0"),
                "ethercat.joint[1]: SubDevice at position 0 drives an earlier joint",
            ),
            (
                ("gear_ratio = 100.0", "gear_ratio = 0.0"),
                "ethercat.joint[1].gear_ratio",
            ),
            (
                ("counts_per_rev = 131072", "counts_per_rev = 0.5"),
                "ethercat.joint[0].counts_per_rev",
            ),
            (
                ("offset_rad = -1.5", "offset_rad = nan"),
                "ethercat.joint[1].offset_rad",
            ),
            (
                ("rated_torque_mnm = 640", "rated_torque_mnm = 0"),
                "rated_torque_mnm: must be above 0",
            ),
            (
                ("interface = \"ecm0\"", "interface = \"\""),
                "ethercat.interface",
            ),
            (
                ("sync = \"dc-sync0\"", "sync = \"dc\""),
                "unknown variant `dc`",
            ),
            (
                ("sync = \"dc-sync0\"", "pdo_watchdog_ms = 0"),
                "ethercat.pdo_watchdog_ms: 0 is outside",
            ),
            (
                ("sync = \"dc-sync0\"", "exchange_timeout_us = 5"),
                "ethercat.exchange_timeout_us",
            ),
            (
                ("sync = \"dc-sync0\"", "link_loss_ms = 5000"),
                "ethercat.link_loss_ms",
            ),
            (
                ("sync = \"dc-sync0\"", "speed = 3"),
                "unknown field `speed`",
            ),
            (
                ("counts_per_rev = 131072", "counts_per_rev = \"x\""),
                "invalid type",
            ),
        ] {
            let e = error_of(edit);
            assert!(e.starts_with("bus.toml"), "{e}");
            assert!(e.contains(needle), "{edit:?}: {e}");
        }
        let e = BusConfig::parse("[ethercat]\ninterface = \"x\"\njoint = []\n", "b").unwrap_err();
        assert!(e.to_string().contains("0 joints; 1 to 8"), "{e}");
    }
}
