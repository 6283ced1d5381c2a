//! Helpers: the namespace with its veth pair, the emulator process, the ethercrab MainDevice
//! inside the namespace, and the CiA 402 / process data conventions of the emulated drives.

use ethercrab::std::{ethercat_now, tx_rx_task};
use ethercrab::subdevice_group::Op;
use ethercrab::{
    DefaultLock, MainDevice, MainDeviceConfig, PduRx, PduTx, SubDeviceGroup, Timeouts,
};
pub use halc_ecat_emulator::rig::{
    enter_namespace, wait_until_up, Emulator, Netns, MAIN_IF, SUB_IF,
};
use halc_ethercat::cia402::{next_controlword, PowerState, Target};
use std::time::Duration;

/// The emulator binary of this crate.
pub fn emulator_binary() -> &'static std::path::Path {
    std::path::Path::new(env!("CARGO_BIN_EXE_ecat-emulator"))
}

/// Whether the tests can run here (root, iproute2); prints why not.
pub fn can_run(test: &str) -> bool {
    init_logging();
    halc_ecat_emulator::rig::can_run(test)
}
/// Largest ring the tests build.
pub const MAX_SUBDEVICES: usize = 8;
/// Process data image of the group [bytes].
pub const MAX_PDI: usize = 256;
/// The group in OP.
pub type OpGroup = SubDeviceGroup<MAX_SUBDEVICES, MAX_PDI, DefaultLock, Op>;

/// Logs of ethercrab (through `log`) and of the tests go to the test output; `RUST_LOG`
/// selects them (e.g. `RUST_LOG=ethercrab=debug`), default warnings only.
fn init_logging() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let filter = tracing_subscriber::EnvFilter::try_from_default_env()
            .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
        let _ = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_test_writer()
            .try_init();
    });
}

/// Runs ethercrab's TX/RX task on `ecm0` in a thread that has joined the namespace. The thread
/// ends with the test process.
pub fn spawn_tx_rx(ns: &Netns, tx: PduTx<'static>, rx: PduRx<'static>) {
    let name = ns.name.clone();
    std::thread::spawn(move || {
        enter_namespace(&name);
        let task = tx_rx_task(MAIN_IF, tx, rx).expect("open ecm0");
        let _ = futures_lite::future::block_on(task);
    });
}

/// Timeouts generous enough for a loaded 2-core machine.
pub fn timeouts() -> Timeouts {
    Timeouts {
        pdu: Duration::from_millis(500),
        state_transition: Duration::from_secs(5),
        eeprom: Duration::from_millis(200),
        wait_loop_delay: Duration::from_millis(1),
        mailbox_echo: Duration::from_millis(500),
        mailbox_response: Duration::from_secs(2),
    }
}

/// Few DC static sync iterations: the emulated clocks do not drift.
pub fn maindevice_config() -> MainDeviceConfig {
    MainDeviceConfig {
        dc_static_sync_iterations: 100,
        ..MainDeviceConfig::default()
    }
}

/// A MainDevice on its own static PDU storage (one per test: a storage splits only once).
#[macro_export]
macro_rules! maindevice {
    ($ns:expr) => {{
        static STORAGE: ethercrab::PduStorage<16, { ethercrab::PduStorage::element_size(1100) }> =
            ethercrab::PduStorage::new();
        let (tx, rx, pdu_loop) = STORAGE.try_split().expect("split the PDU storage once");
        $crate::support::spawn_tx_rx($ns, tx, rx);
        ethercrab::MainDevice::new(
            pdu_loop,
            $crate::support::timeouts(),
            $crate::support::maindevice_config(),
        )
    }};
}

/// Inputs of one drive (the bridge's TxPDO and its decoding).
pub use halc_ethercat::pdo::Inputs;

/// The CiA 402 states the tests look for, from the bridge's decoding of the statusword.
pub trait PowerStates {
    fn operation_enabled(&self) -> bool;
    fn fault(&self) -> bool;
}

impl PowerStates for Inputs {
    fn operation_enabled(&self) -> bool {
        PowerState::of(self.statusword) == PowerState::OperationEnabled
    }

    fn fault(&self) -> bool {
        PowerState::of(self.statusword) == PowerState::Fault
    }
}

/// The controlword that moves a drive one step towards Operation enabled (the bridge's).
pub fn towards_enabled(statusword: u16) -> u16 {
    next_controlword(statusword, Target::Enabled, 0)
}

/// Process data watchdog the tests run with unless they test it: 500 ms (5000 x 100 us), long
/// enough for a loaded test machine, where a cycle can stall for more than the 100 ms default.
pub const TEST_WATCHDOG: u16 = 5000;

/// Configures drive `i` in PRE-OP as the bridge will: PDO mapping over CoE, CST mode, the
/// watchdog time ([`TEST_WATCHDOG`]), and checks the rated torque.
pub async fn configure_drive<S: std::ops::Deref<Target = ethercrab::SubDevice>>(
    sd: &ethercrab::SubDeviceRef<'_, S>,
    i: usize,
) -> Result<(), String> {
    let e = |what: &'static str| {
        move |err: ethercrab::error::Error| format!("SubDevice {i} {what}: {err}")
    };
    sd.sdo_write(0x1c12, 0, 0u8).await.map_err(e("0x1C12"))?;
    sd.sdo_write(0x1c13, 0, 0u8).await.map_err(e("0x1C13"))?;
    sd.sdo_write_array(0x1600, [0x6040_0010u32, 0x6071_0010, 0x6060_0008])
        .await
        .map_err(e("0x1600"))?;
    sd.sdo_write_array(
        0x1a00,
        [
            0x6041_0010u32,
            0x6064_0020,
            0x606c_0020,
            0x6077_0010,
            0x603f_0010,
        ],
    )
    .await
    .map_err(e("0x1A00"))?;
    sd.sdo_write_array(0x1c12, [0x1600u16])
        .await
        .map_err(e("0x1C12 assign"))?;
    sd.sdo_write_array(0x1c13, [0x1a00u16])
        .await
        .map_err(e("0x1C13 assign"))?;
    sd.sdo_write(0x6060, 0, 10u8).await.map_err(e("0x6060"))?;
    sd.register_write(0x0420u16, TEST_WATCHDOG)
        .await
        .map_err(e("watchdog time 0x0420"))?;
    let rated: u32 = sd.sdo_read(0x6076, 0).await.map_err(e("0x6076"))?;
    if rated != 10_000 {
        return Err(format!("SubDevice {i}: rated torque {rated} mNm"));
    }
    Ok(())
}

/// Brings the ring up as the bridge will: discovery with SII names and identity, PDO mapping
/// over CoE, rated torque read, CST mode, the watchdog time ([`TEST_WATCHDOG`]), OP. Errors
/// name what is wrong.
pub async fn bring_up(md: &MainDevice<'static>, expected: usize) -> Result<OpGroup, String> {
    let group = md
        .init_single_group::<MAX_SUBDEVICES, MAX_PDI>(ethercat_now)
        .await
        .map_err(|e| format!("init: {e}"))?;
    if group.len() != expected {
        return Err(format!(
            "SubDevice missing at position {}: found {} of {expected}",
            group.len(),
            group.len()
        ));
    }
    for (i, sd) in group.iter(md).enumerate() {
        let id = sd.identity();
        if sd.name() != halc_ecat_emulator::sii::ORDER_STRING
            || id.vendor_id != halc_ecat_emulator::sii::VENDOR_ID
            || id.product_id != halc_ecat_emulator::sii::PRODUCT_CODE
            || id.serial != i as u32 + 1
            || sd.configured_address() != 0x1000 + i as u16
        {
            return Err(format!(
                "SubDevice {i}: unexpected name {:?} / identity {id}",
                sd.name()
            ));
        }
        configure_drive(&sd, i).await?;
    }
    let group = group
        .into_op(md)
        .await
        .map_err(|e| format!("into OP: {e}"))?;
    for (i, sd) in group.iter(md).enumerate() {
        let io = sd.io_raw();
        if io.inputs().len() != 14 || io.outputs().len() != 5 {
            return Err(format!(
                "SubDevice {i}: process data {} in / {} out bytes",
                io.inputs().len(),
                io.outputs().len()
            ));
        }
    }
    Ok(group)
}

thread_local! {
    /// Duration of the last `tx_rx` of [`cycle`] on this thread.
    pub static LAST_ROUND_TRIP: std::cell::Cell<Duration> = const { std::cell::Cell::new(Duration::ZERO) };
}

/// One cycle: `command(i, inputs of the last cycle) -> (controlword, torque per mille)` is written
/// to every drive, then one exchange. Returns the working counter and the new inputs.
pub async fn cycle(
    group: &OpGroup,
    md: &MainDevice<'static>,
    last: &[Inputs],
    mut command: impl FnMut(usize, &Inputs) -> (u16, i16),
) -> (u16, Vec<Inputs>) {
    for (i, sd) in group.iter(md).enumerate() {
        let (cw, torque) = command(i, &last[i]);
        let mut o = sd.outputs_raw_mut();
        o[0..2].copy_from_slice(&cw.to_le_bytes());
        o[2..4].copy_from_slice(&torque.to_le_bytes());
        o[4] = 10;
    }
    let t0 = std::time::Instant::now();
    let response = group.tx_rx(md).await.expect("tx/rx");
    LAST_ROUND_TRIP.with(|c| c.set(t0.elapsed()));
    let inputs = group
        .iter(md)
        .map(|sd| Inputs::decode(&sd.inputs_raw()))
        .collect();
    std::thread::sleep(Duration::from_millis(1));
    (response.working_counter, inputs)
}

/// Cycles until every drive is in Operation enabled (at most 100 cycles) with `torque(i)`.
pub async fn enable_all(
    group: &OpGroup,
    md: &MainDevice<'static>,
    torque: impl Fn(usize) -> i16,
) -> Vec<Inputs> {
    let mut last = vec![Inputs::default(); group.len()];
    for _ in 0..100 {
        let (wkc, now) = cycle(group, md, &last, |i, s| {
            (towards_enabled(s.statusword), torque(i))
        })
        .await;
        assert_eq!(wkc as usize, 3 * group.len(), "working counter");
        last = now;
        if last.iter().all(PowerStates::operation_enabled) {
            return last;
        }
    }
    panic!("drives not enabled after 100 cycles: {last:?}");
}
