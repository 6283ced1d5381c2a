//! Start-up: discovery, the checks that the ring is the one the bus config describes, the
//! CoE configuration of every drive in PRE-OP (PDO mapping, CST, watchdog, DC), and OP. Every
//! error names the joint, the SubDevice and what is wrong.

use std::time::Duration;

use ethercrab::subdevice_group::DcConfiguration;
use ethercrab::{DcSync, MainDevice, MainDeviceConfig, PduStorage, SubDeviceGroup, Timeouts};

use crate::bus_config::{BusConfig, SubDeviceAddress, SyncMode};
use crate::link::{Link, LinkError};
use crate::pdo::{Scaling, RX_BYTES, RX_PDO, TX_BYTES, TX_PDO};
use crate::raw_socket::{RawSocket, SocketOpenError};

/// Most SubDevices in the ring (the joints' drives and any others).
pub const MAX_SUBDEVICES: usize = 16;
/// Largest process data image of the ring [bytes].
pub const MAX_PDI: usize = 1024;
/// PDU slots: one cyclic frame plus start-up's parallel requests.
const MAX_FRAMES: usize = 16;
/// Largest frame payload.
const MAX_FRAME_PAYLOAD: usize = 1100;

/// The ring in OP, without or with distributed clocks.
pub enum OpGroup {
    /// Free run.
    Free(
        SubDeviceGroup<
            MAX_SUBDEVICES,
            MAX_PDI,
            ethercrab::DefaultLock,
            ethercrab::subdevice_group::Op,
        >,
    ),
    /// DC SYNC0.
    Dc(
        SubDeviceGroup<
            MAX_SUBDEVICES,
            MAX_PDI,
            ethercrab::DefaultLock,
            ethercrab::subdevice_group::Op,
            ethercrab::subdevice_group::HasDc,
        >,
    ),
}

/// `$body` with `$g` bound to the ring's group, with or without distributed clocks (two
/// types: ethercrab's DC typestate).
macro_rules! with_group {
    ($group:expr, $g:ident => $body:expr) => {
        match $group {
            OpGroup::Free($g) => $body,
            OpGroup::Dc($g) => $body,
        }
    };
}
pub(crate) use with_group;

/// One joint's drive as found on the ring.
#[derive(Debug, Clone, Copy)]
pub struct JointIo {
    /// Index of its SubDevice in the group (= ring position).
    pub index: usize,
    /// Its configured station address.
    pub station_address: u16,
    /// Unit scaling (with the rated torque read from the drive).
    pub scaling: Scaling,
    /// The drive's rated torque 0x6076 [mNm].
    pub rated_torque_mnm: u32,
}

/// The ring, up and in OP.
pub struct Ring {
    /// The MainDevice (leaked: ethercrab's storage is `'static`, one per process).
    pub maindevice: &'static MainDevice<'static>,
    /// The group of every SubDevice.
    pub group: OpGroup,
    /// The wire.
    pub link: Link,
    /// Per joint, in joint order.
    pub joints: Vec<JointIo>,
    /// Working counter of a cyclic exchange with every SubDevice answering.
    pub expected_working_counter: u16,
    /// The process data watchdog value for 0x0420 that the config asks for (written at enable).
    pub watchdog_value: u16,
}

/// Why the ring could not be brought up.
#[derive(Debug, thiserror::Error)]
pub enum BringUpError {
    /// The interface could not be opened.
    #[error("cannot open the EtherCAT interface")]
    Socket(#[from] SocketOpenError),
    /// ethercrab's PDU storage was split before (one ring per process).
    #[error("the EtherCAT PDU storage is in use (one ring per process)")]
    Storage,
    /// The wire failed during start-up.
    #[error("{what}")]
    Link {
        /// What was being done.
        what: String,
        /// The wire's error.
        #[source]
        source: LinkError,
    },
    /// ethercrab refused a step.
    #[error("{what}: {source}")]
    Bus {
        /// What was being done.
        what: String,
        /// ethercrab's error.
        source: ethercrab::error::Error,
    },
    /// The ring is not what the config says.
    #[error("{0}")]
    Ring(String),
}

/// Timeouts of ethercrab's start-up steps.
fn timeouts(config: &BusConfig) -> Timeouts {
    let t = Duration::from_millis(u64::from(config.startup_timeout_ms));
    Timeouts {
        pdu: t.min(Duration::from_millis(500)),
        state_transition: t,
        eeprom: t.min(Duration::from_millis(500)),
        wait_loop_delay: Duration::from_millis(1),
        mailbox_echo: t.min(Duration::from_millis(500)),
        mailbox_response: t,
    }
}

/// Brings the ring on `config.interface` up for the `config.joints` and into OP.
pub fn bring_up(config: &BusConfig, period: Duration) -> Result<Ring, BringUpError> {
    static STORAGE: PduStorage<MAX_FRAMES, { PduStorage::element_size(MAX_FRAME_PAYLOAD) }> =
        PduStorage::new();
    let socket = RawSocket::open(&config.interface)?;
    let (tx, rx, pdu_loop) = STORAGE.try_split().map_err(|_| BringUpError::Storage)?;
    let md: &'static MainDevice<'static> = Box::leak(Box::new(MainDevice::new(
        pdu_loop,
        timeouts(config),
        MainDeviceConfig {
            dc_static_sync_iterations: 1000,
            ..MainDeviceConfig::default()
        },
    )));
    let mut link = Link::new(socket, tx, rx);
    // Bounds each start-up future beyond ethercrab's own timeouts.
    let budget = Duration::from_millis(u64::from(config.startup_timeout_ms)) * 4;
    let run = |what: &str| {
        let what = what.to_owned();
        move |e: LinkError| BringUpError::Link { what, source: e }
    };
    let bus = |what: String| move |source| BringUpError::Bus { what, source };

    let mut group = link
        .run(
            md.init_single_group::<MAX_SUBDEVICES, MAX_PDI>(ethercrab::std::ethercat_now),
            budget,
        )
        .map_err(run("discovery"))?
        .map_err(bus(format!("discovery on {}", config.interface)))?;
    let found = group.len();

    // Which SubDevice drives each joint.
    let mut indices = Vec::with_capacity(config.joints.len());
    for (j, joint) in config.joints.iter().enumerate() {
        let index = match joint.address {
            SubDeviceAddress::Position(p) => (usize::from(p) < found).then_some(usize::from(p)),
            SubDeviceAddress::Alias(a) => group.iter(md).position(|sd| sd.alias_address() == a),
        };
        let Some(index) = index else {
            return Err(BringUpError::Ring(format!(
                "SubDevice missing: joint {} is driven by the {}, but the ring on {} has {found} SubDevice(s){}",
                j + 1,
                joint.address,
                config.interface,
                if found == 0 { " (no answer: cable, interface or power?)" } else { "" }
            )));
        };
        indices.push(index);
    }

    // PRE-OP: every joint's drive configured over CoE.
    let mut joints: Vec<Option<JointIo>> = vec![None; indices.len()];
    let mut divider = 0u16;
    for (index, mut sd) in group.iter_mut(md).enumerate() {
        let Some(j) = indices.iter().position(|&i| i == index) else {
            continue;
        };
        let joint = &config.joints[j];
        let who = format!("joint {} ({} {:?})", j + 1, joint.address, sd.name());
        let step = |what: &str| format!("{who}: {what}");
        macro_rules! sdo {
            ($fut:expr, $what:expr) => {
                link.run($fut, budget)
                    .map_err(run(&step($what)))?
                    .map_err(bus(step($what)))?
            };
        }
        let modes: u32 = sdo!(
            sd.sdo_read(0x6502, 0),
            "reading the supported drive modes 0x6502"
        );
        if modes & (1 << 9) == 0 {
            return Err(BringUpError::Ring(step(&format!(
                "the drive does not support cyclic synchronous torque (0x6502 = {modes:#010x}, bit 9 clear)"
            ))));
        }
        sdo!(
            sd.sdo_write(0x1c12, 0, 0u8),
            "clearing the RxPDO assignment 0x1C12"
        );
        sdo!(
            sd.sdo_write(0x1c13, 0, 0u8),
            "clearing the TxPDO assignment 0x1C13"
        );
        sdo!(
            sd.sdo_write_array(RX_PDO.0, RX_PDO.1),
            "mapping the RxPDO 0x1600"
        );
        sdo!(
            sd.sdo_write_array(TX_PDO.0, TX_PDO.1),
            "mapping the TxPDO 0x1A00"
        );
        sdo!(
            sd.sdo_write_array(0x1c12, [RX_PDO.0]),
            "assigning the RxPDO 0x1C12"
        );
        sdo!(
            sd.sdo_write_array(0x1c13, [TX_PDO.0]),
            "assigning the TxPDO 0x1C13"
        );
        sdo!(
            sd.sdo_write(0x6060, 0, crate::pdo::MODE_CST),
            "setting CST mode 0x6060"
        );
        let rated: u32 = sdo!(sd.sdo_read(0x6076, 0), "reading the rated torque 0x6076");
        if rated == 0 {
            return Err(BringUpError::Ring(step(
                "the drive reports a rated torque 0x6076 of 0",
            )));
        }
        if let Some(want) = joint.rated_torque_mnm.filter(|&w| w != rated) {
            return Err(BringUpError::Ring(step(&format!(
                "the drive's rated torque 0x6076 is {rated} mNm, the bus config says {want} mNm"
            ))));
        }
        if config.sync == SyncMode::DcSync0 {
            let supported: u16 = sdo!(
                sd.sdo_read(0x1c32, 4),
                "reading the supported sync modes 0x1C32:04"
            );
            if supported & 0x0004 == 0 {
                return Err(BringUpError::Ring(step(&format!(
                    "sync = \"dc-sync0\" but the drive does not support DC SYNC0 (0x1C32:04 = {supported:#06x})"
                ))));
            }
            sdo!(
                sd.sdo_write(0x1c32, 1, 2u16),
                "selecting DC SYNC0 0x1C32:01"
            );
            let cycle = u32::try_from(period.as_nanos()).unwrap_or(u32::MAX);
            sdo!(
                sd.sdo_write(0x1c32, 2, cycle),
                "setting the cycle time 0x1C32:02"
            );
            sd.set_dc_sync(DcSync::Sync0);
        }
        divider = sdo!(
            sd.register_read::<u16>(0x0400u16),
            "reading the watchdog divider 0x0400"
        );
        // Long during start-up: the drives are not enabled yet, and the serving loop starts
        // later (written to the configured value at enable).
        sdo!(
            sd.register_write(0x0420u16, u16::MAX),
            "setting the start-up watchdog 0x0420"
        );
        joints[j] = Some(JointIo {
            index,
            station_address: sd.configured_address(),
            scaling: Scaling::new(joint, rated),
            rated_torque_mnm: rated,
        });
    }
    let joints: Vec<JointIo> = joints.into_iter().flatten().collect();
    let watchdog_value = watchdog_value(config.pdo_watchdog_ms, divider)
        .map_err(|why| BringUpError::Ring(format!("ethercat.pdo_watchdog_ms: {why}")))?;

    let group = match config.sync {
        SyncMode::FreeRun => OpGroup::Free(
            link.run(group.into_op(md), budget)
                .map_err(run("into OP"))?
                .map_err(bus("into OP".into()))?,
        ),
        SyncMode::DcSync0 => {
            let g = link
                .run(group.into_pre_op_pdi(md), budget)
                .map_err(run("into PRE-OP with process data"))?
                .map_err(bus("into PRE-OP with process data".into()))?;
            let g = link
                .run(
                    g.configure_dc_sync(
                        md,
                        DcConfiguration {
                            start_delay: Duration::from_millis(100),
                            sync0_period: period,
                            sync0_shift: Duration::ZERO,
                        },
                    ),
                    budget,
                )
                .map_err(run("configuring SYNC0"))?
                .map_err(bus("configuring SYNC0".into()))?;
            let g = link
                .run(g.into_safe_op(md), budget)
                .map_err(run("into SAFE-OP"))?
                .map_err(bus("into SAFE-OP".into()))?;
            OpGroup::Dc(
                link.run(g.into_op(md), budget)
                    .map_err(run("into OP"))?
                    .map_err(bus("into OP".into()))?,
            )
        }
    };

    let mut expected = 0u16;
    for (i, (inputs, outputs)) in group.io_sizes(md).into_iter().enumerate() {
        if let Some(j) = joints.iter().position(|j| j.index == i) {
            if inputs != TX_BYTES || outputs != RX_BYTES {
                return Err(BringUpError::Ring(format!(
                    "joint {}: the drive maps {inputs} input and {outputs} output bytes, not {TX_BYTES} and {RX_BYTES}",
                    j + 1
                )));
            }
        }
        expected += u16::from(inputs > 0) + 2 * u16::from(outputs > 0);
    }
    Ok(Ring {
        maindevice: md,
        group,
        link,
        joints,
        expected_working_counter: expected,
        watchdog_value,
    })
}

/// The 0x0420 value for `ms` with the ESC's watchdog divider 0x0400: one unit is
/// `(divider + 2) * 40 ns`.
pub fn watchdog_value(ms: u32, divider: u16) -> Result<u16, String> {
    let unit_ns = (u64::from(divider) + 2) * 40;
    let value = (u64::from(ms) * 1_000_000).div_ceil(unit_ns);
    u16::try_from(value).map_err(|_| {
        format!(
            "{ms} ms is beyond the SubDevices' watchdog ({} ms at divider {divider})",
            unit_ns * 65_535 / 1_000_000
        )
    })
}

impl OpGroup {
    /// Input and output bytes of every SubDevice, in ring order.
    pub fn io_sizes(&self, md: &MainDevice<'_>) -> Vec<(usize, usize)> {
        with_group!(self, g => g
            .iter(md)
            .map(|sd| (sd.io_raw().inputs().len(), sd.io_raw().outputs().len()))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_watchdog_value_follows_the_divider() {
        // The default divider 2498: 100 us units.
        assert_eq!(watchdog_value(100, 2498), Ok(1000));
        assert_eq!(watchdog_value(1, 2498), Ok(10));
        assert!(watchdog_value(6554, 2498).unwrap_err().contains("6553 ms"));
    }
}
