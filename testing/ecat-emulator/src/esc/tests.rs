//! The ESC and the ring, driven by frames built here (no socket).

use crate::emulator::{build_ring, EmulatorConfig};
use crate::esc::Esc;
use crate::frame::tests::build;
use crate::ring::Ring;
use crate::sii;

const APRD: u8 = 1;
const APWR: u8 = 2;
const FPRD: u8 = 4;
const FPWR: u8 = 5;
const BRD: u8 = 7;
const BWR: u8 = 8;
const LRW: u8 = 12;
const FRMW: u8 = 14;

fn ring(n: u16) -> Ring {
    build_ring(&EmulatorConfig {
        subdevices: n,
        ..EmulatorConfig::default()
    })
    .unwrap()
}

fn ap(position: u16, register: u16) -> u32 {
    u32::from(0u16.wrapping_sub(position)) | u32::from(register) << 16
}

fn fp(address: u16, register: u16) -> u32 {
    u32::from(address) | u32::from(register) << 16
}

/// Sends one frame; returns each datagram's data and working counter.
fn exchange(ring: &mut Ring, now_ns: u64, datagrams: &[(u8, u32, Vec<u8>)]) -> Vec<(Vec<u8>, u16)> {
    let mut f = build(datagrams);
    ring.process_frame(&mut f, now_ns).expect("valid frame");
    assert_eq!(f[6] & 0x02, 0x02, "source MAC marked by the ring");
    let layout = crate::frame::parse(&f).unwrap();
    layout
        .datagrams
        .iter()
        .map(|&(at, len)| {
            let data = f[at + 10..at + 10 + len].to_vec();
            let wkc = u16::from_le_bytes([f[at + 10 + len], f[at + 11 + len]]);
            (data, wkc)
        })
        .collect()
}

fn one(ring: &mut Ring, now_ns: u64, cmd: u8, addr: u32, data: Vec<u8>) -> (Vec<u8>, u16) {
    exchange(ring, now_ns, &[(cmd, addr, data)]).remove(0)
}

fn assign_addresses(r: &mut Ring, n: u16) {
    for i in 0..n {
        let (_, wkc) = one(
            r,
            0,
            APWR,
            ap(i, 0x0010),
            (0x1000 + i).to_le_bytes().to_vec(),
        );
        assert_eq!(wkc, 1);
    }
}

fn sm_config(start: u16, len: u16, control: u8, enable: bool) -> Vec<u8> {
    let mut v = start.to_le_bytes().to_vec();
    v.extend_from_slice(&len.to_le_bytes());
    v.extend_from_slice(&[control, 0, u8::from(enable), 0]);
    v
}

fn al_state(r: &mut Ring, address: u16) -> u16 {
    let (d, _) = one(r, 0, FPRD, fp(address, 0x0130), vec![0; 2]);
    u16::from_le_bytes([d[0], d[1]])
}

fn request_state(r: &mut Ring, address: u16, state: u16) {
    let (_, wkc) = one(
        r,
        0,
        FPWR,
        fp(address, 0x0120),
        state.to_le_bytes().to_vec(),
    );
    assert_eq!(wkc, 1);
}

fn to_pre_op(r: &mut Ring, address: u16) {
    one(
        r,
        0,
        FPWR,
        fp(address, 0x0800),
        sm_config(sii::MBX_OUT_START, sii::MBX_LEN, 0x26, true),
    );
    one(
        r,
        0,
        FPWR,
        fp(address, 0x0808),
        sm_config(sii::MBX_IN_START, sii::MBX_LEN, 0x22, true),
    );
    request_state(r, address, 2);
    assert_eq!(al_state(r, address), 0x0002);
}

/// SMs 2/3 and FMMUs 0/1 for the default mapping, logical inputs at `logical_in`, outputs at
/// `logical_out`; then SAFE-OP and OP.
fn to_op(r: &mut Ring, address: u16, logical_in: u32, logical_out: u32, now_ns: u64) {
    one(
        r,
        now_ns,
        FPWR,
        fp(address, 0x0810),
        sm_config(sii::PD_OUT_START, 5, 0x64, true),
    );
    one(
        r,
        now_ns,
        FPWR,
        fp(address, 0x0818),
        sm_config(sii::PD_IN_START, 14, 0x20, true),
    );
    let fmmu = |logical: u32, len: u16, physical: u16, write: bool| {
        let mut v = logical.to_le_bytes().to_vec();
        v.extend_from_slice(&len.to_le_bytes());
        v.extend_from_slice(&[0, 7]);
        v.extend_from_slice(&physical.to_le_bytes());
        v.extend_from_slice(&[0, if write { 2 } else { 1 }, 1, 0, 0, 0]);
        v
    };
    one(
        r,
        now_ns,
        FPWR,
        fp(address, 0x0600),
        fmmu(logical_out, 5, sii::PD_OUT_START, true),
    );
    one(
        r,
        now_ns,
        FPWR,
        fp(address, 0x0610),
        fmmu(logical_in, 14, sii::PD_IN_START, false),
    );
    request_state(r, address, 4);
    assert_eq!(al_state(r, address), 0x0004);
    request_state(r, address, 8);
    assert_eq!(al_state(r, address), 0x0008);
}

#[test]
fn broadcast_read_counts_every_subdevice_and_auto_increment_addresses_one() {
    let mut r = ring(7);
    let (d, wkc) = one(&mut r, 0, BRD, 0, vec![0]);
    assert_eq!(wkc, 7);
    assert_eq!(d, [0xee]);
    assign_addresses(&mut r, 7);
    let (d, wkc) = one(&mut r, 0, APRD, ap(3, 0x0010), vec![0; 2]);
    assert_eq!((d, wkc), (0x1003u16.to_le_bytes().to_vec(), 1));
    let (d, wkc) = one(&mut r, 0, FPRD, fp(0x1006, 0x0010), vec![0; 2]);
    assert_eq!((d, wkc), (0x1006u16.to_le_bytes().to_vec(), 1));
    let (_, wkc) = one(&mut r, 0, FPRD, fp(0x1007, 0x0010), vec![0; 2]);
    assert_eq!(wkc, 0, "no SubDevice at 0x1007");
    let (_, wkc) = one(&mut r, 0, APRD, ap(7, 0x0010), vec![0; 2]);
    assert_eq!(wkc, 0, "auto-increment past the end addresses nobody");
}

#[test]
fn read_only_registers_ignore_writes_but_count() {
    let mut r = ring(1);
    let (_, wkc) = one(&mut r, 0, BWR, 0x0000_0000, vec![0x55]);
    assert_eq!(wkc, 1);
    let (d, _) = one(&mut r, 0, BRD, 0, vec![0]);
    assert_eq!(d, [0xee]);
}

#[test]
fn the_sii_is_read_through_the_register_interface() {
    let mut r = ring(2);
    assign_addresses(&mut r, 2);
    // Vendor and product at word 8, read 8 bytes at a time.
    let mut req = 0x0100u16.to_le_bytes().to_vec();
    req.extend_from_slice(&8u32.to_le_bytes());
    one(&mut r, 0, FPWR, fp(0x1001, 0x0502), req);
    let (ctl, _) = one(&mut r, 0, FPRD, fp(0x1001, 0x0502), vec![0; 2]);
    let ctl = u16::from_le_bytes([ctl[0], ctl[1]]);
    assert_eq!(ctl & 0x8000, 0, "not busy");
    assert_ne!(ctl & 0x0040, 0, "8-byte reads");
    let (d, _) = one(&mut r, 0, FPRD, fp(0x1001, 0x0508), vec![0; 8]);
    assert_eq!(
        u32::from_le_bytes(d[0..4].try_into().unwrap()),
        sii::VENDOR_ID
    );
    assert_eq!(
        u32::from_le_bytes(d[4..8].try_into().unwrap()),
        sii::PRODUCT_CODE
    );
    // With the PDI owning the SII the command is not executed.
    one(&mut r, 0, FPWR, fp(0x1001, 0x0500), vec![1, 0]);
    let mut req = 0x0100u16.to_le_bytes().to_vec();
    req.extend_from_slice(&0x0eu32.to_le_bytes());
    one(&mut r, 0, FPWR, fp(0x1001, 0x0502), req);
    let (d, _) = one(&mut r, 0, FPRD, fp(0x1001, 0x0508), vec![0; 4]);
    assert_eq!(
        u32::from_le_bytes(d[0..4].try_into().unwrap()),
        sii::VENDOR_ID,
        "unchanged"
    );
}

#[test]
fn pre_op_needs_the_mailbox_sync_managers_and_errors_need_an_acknowledge() {
    let mut r = ring(1);
    assign_addresses(&mut r, 1);
    request_state(&mut r, 0x1000, 2);
    assert_eq!(al_state(&mut r, 0x1000), 0x0011, "INIT with error");
    let (code, _) = one(&mut r, 0, FPRD, fp(0x1000, 0x0134), vec![0; 2]);
    assert_eq!(u16::from_le_bytes([code[0], code[1]]), 0x0016);
    one(
        &mut r,
        0,
        FPWR,
        fp(0x1000, 0x0800),
        sm_config(sii::MBX_OUT_START, sii::MBX_LEN, 0x26, true),
    );
    one(
        &mut r,
        0,
        FPWR,
        fp(0x1000, 0x0808),
        sm_config(sii::MBX_IN_START, sii::MBX_LEN, 0x22, true),
    );
    request_state(&mut r, 0x1000, 2);
    assert_eq!(
        al_state(&mut r, 0x1000),
        0x0011,
        "not acknowledged: ignored"
    );
    request_state(&mut r, 0x1000, 0x12);
    assert_eq!(al_state(&mut r, 0x1000), 0x0002);
    request_state(&mut r, 0x1000, 8);
    assert_eq!(al_state(&mut r, 0x1000), 0x0012, "PRE-OP to OP is invalid");
    let (code, _) = one(&mut r, 0, FPRD, fp(0x1000, 0x0134), vec![0; 2]);
    assert_eq!(u16::from_le_bytes([code[0], code[1]]), 0x0011);
}

#[test]
fn safe_op_refuses_a_process_data_size_that_does_not_match_the_mapping() {
    let mut r = ring(1);
    assign_addresses(&mut r, 1);
    to_pre_op(&mut r, 0x1000);
    one(
        &mut r,
        0,
        FPWR,
        fp(0x1000, 0x0810),
        sm_config(sii::PD_OUT_START, 4, 0x64, true),
    );
    one(
        &mut r,
        0,
        FPWR,
        fp(0x1000, 0x0818),
        sm_config(sii::PD_IN_START, 14, 0x20, true),
    );
    request_state(&mut r, 0x1000, 4);
    assert_eq!(al_state(&mut r, 0x1000), 0x0012);
    let (code, _) = one(&mut r, 0, FPRD, fp(0x1000, 0x0134), vec![0; 2]);
    assert_eq!(u16::from_le_bytes([code[0], code[1]]), 0x001d);
}

#[test]
fn an_sdo_upload_goes_through_the_mailbox_handshake() {
    let mut r = ring(1);
    assign_addresses(&mut r, 1);
    to_pre_op(&mut r, 0x1000);
    let (_, wkc) = one(&mut r, 0, FPRD, fp(0x1000, sii::MBX_IN_START), vec![0; 128]);
    assert_eq!(wkc, 0, "empty read mailbox is not served");
    let mut req = vec![
        10, 0, 0, 0, 0, 0x13, 0x00, 0x20, 0x40, 0x76, 0x60, 0, 0, 0, 0, 0,
    ];
    req.resize(128, 0);
    let (_, wkc) = one(&mut r, 0, FPWR, fp(0x1000, sii::MBX_OUT_START), req.clone());
    assert_eq!(wkc, 1);
    let (status, _) = one(&mut r, 0, FPRD, fp(0x1000, 0x080d), vec![0]);
    assert_eq!(status[0] & 0x08, 0x08, "SM1 full");
    let (reply, wkc) = one(&mut r, 0, FPRD, fp(0x1000, sii::MBX_IN_START), vec![0; 128]);
    assert_eq!(wkc, 1);
    assert_eq!(reply[8], 0x43);
    assert_eq!(
        u32::from_le_bytes(reply[12..16].try_into().unwrap()),
        10_000
    );
    let (status, _) = one(&mut r, 0, FPRD, fp(0x1000, 0x080d), vec![0]);
    assert_eq!(status[0] & 0x08, 0, "reading the last byte emptied SM1");
}

#[test]
fn lrw_exchanges_process_data_with_three_per_subdevice_and_the_watchdog_stops_torque() {
    let mut r = ring(2);
    assign_addresses(&mut r, 2);
    for (i, addr) in [0x1000u16, 0x1001].into_iter().enumerate() {
        to_pre_op(&mut r, addr);
        to_op(&mut r, addr, 14 * i as u32, 28 + 5 * i as u32, 0);
    }
    let mut t = 0u64;
    let mut last = Vec::new();
    for cw in [0x00u16, 0x06, 0x07, 0x0f, 0x0f, 0x0f] {
        let mut pdi = vec![0u8; 38];
        for i in 0..2 {
            let o = 28 + 5 * i;
            pdi[o..o + 2].copy_from_slice(&cw.to_le_bytes());
            pdi[o + 2..o + 4].copy_from_slice(&(if i == 0 { 100i16 } else { -100 }).to_le_bytes());
            pdi[o + 4] = 10;
        }
        t += 1_000_000;
        let (d, wkc) = one(&mut r, t, LRW, 0, pdi);
        assert_eq!(wkc, 6);
        last = d;
    }
    let sw0 = u16::from_le_bytes([last[0], last[1]]);
    assert_eq!(sw0 & 0x6f, 0x27, "operation enabled");
    assert_eq!(i16::from_le_bytes([last[10], last[11]]), 100);
    assert_eq!(i16::from_le_bytes([last[24], last[25]]), -100);
    assert!(r.devices()[0].drive().position_counts() > 0);
    assert!(r.devices()[1].drive().position_counts() < 0);
    // No process data for 100 ms + : watchdog.
    r.tick(t + 150_000_000);
    for d in r.devices() {
        let s = d.status();
        assert_eq!(s.al_status, 0x0014);
        assert_eq!(s.al_status_code, 0x001b);
        assert_eq!(s.torque_permille, 0);
        assert_eq!(s.error_code, crate::drive::ERROR_CODE_WATCHDOG);
        assert_eq!(s.statusword & 0x4f, 0x08);
    }
}

#[test]
fn frmw_distributes_the_reference_system_time() {
    let mut r = ring(3);
    assign_addresses(&mut r, 3);
    let (d, wkc) = one(&mut r, 5_000, FRMW, fp(0x1000, 0x0910), vec![0; 8]);
    assert_eq!(wkc, 3, "one read, two writes");
    assert_ne!(u64::from_le_bytes(d.try_into().unwrap()), 0);
    // Latching receive times: later SubDevices see the frame later, port 1 after port 0.
    one(&mut r, 10_000, BWR, 0x0900 << 16, vec![0; 4]);
    let (p, _) = one(&mut r, 0, FPRD, fp(0x1000, 0x0900), vec![0; 8]);
    let p0 = u32::from_le_bytes(p[0..4].try_into().unwrap());
    let p1 = u32::from_le_bytes(p[4..8].try_into().unwrap());
    assert_eq!(p1.wrapping_sub(p0), 4 * super::HOP_DELAY_NS as u32);
}

#[test]
fn malformed_frames_are_counted_and_change_nothing() {
    let mut r = ring(1);
    let mut f = build(&[(BRD, 0, vec![0])]);
    f[22] = 0x7f;
    let before = f.clone();
    assert!(r.process_frame(&mut f, 0).is_err());
    assert_eq!(f, before);
    assert_eq!(r.counters().malformed, 1);
    assert_eq!(r.counters().frames, 0);
    let (_, wkc) = one(&mut r, 0, 0x3f, 0, vec![0]);
    assert_eq!(wkc, 0);
    assert_eq!(r.counters().unknown_commands, 1);
}

/// The torques and time step of each `step` call.
type Steps = std::sync::Arc<std::sync::Mutex<Vec<(Vec<f64>, f64)>>>;

/// An arm that records what the ring asks of it.
struct RecordingArm {
    dof: usize,
    torques: Steps,
    /// The last `set_drives_enabled`.
    enabled: std::sync::Arc<std::sync::Mutex<Vec<bool>>>,
}

impl crate::joint::ArmModel for RecordingArm {
    fn dof(&self) -> usize {
        self.dof
    }
    fn step(&mut self, tau_nm: &[f64], dt_s: f64) {
        self.torques.lock().unwrap().push((tau_nm.to_vec(), dt_s));
    }
    fn set_drives_enabled(&mut self, enabled: &[bool]) {
        *self.enabled.lock().unwrap() = enabled.to_vec();
    }
    fn position_rad(&self, joint: usize) -> f64 {
        joint as f64
    }
    fn velocity_rad_s(&self, _: usize) -> f64 {
        0.0
    }
}

#[test]
fn the_ring_integrates_the_whole_arm_with_every_drives_torque_and_leaves_extra_joints_unpowered() {
    use crate::drive::{Drive, DriveConfig};
    use crate::sii::{SiiIdentity, SiiImage};
    let torques = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let devices = (0..2u16)
        .map(|p| {
            let id = SiiIdentity {
                vendor_id: 1,
                product_code: 2,
                revision: 3,
                serial: u32::from(p) + 1,
            };
            Esc::new(
                p,
                2,
                Drive::new(DriveConfig::default(), u32::from(p) + 1),
                SiiImage::servo_drive(id, 0),
            )
        })
        .collect();
    let enabled = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let arm = RecordingArm {
        dof: 3,
        torques: torques.clone(),
        enabled: enabled.clone(),
    };
    let mut r = Ring::new(devices, Box::new(arm)).unwrap();
    assert_eq!(
        r.devices()[1].drive().position_counts(),
        (131072.0 / std::f64::consts::TAU).floor() as i32,
        "joint 1 at 1 rad"
    );
    assign_addresses(&mut r, 2);
    for (i, addr) in [0x1000u16, 0x1001].into_iter().enumerate() {
        to_pre_op(&mut r, addr);
        to_op(&mut r, addr, 14 * i as u32, 28 + 5 * i as u32, 0);
    }
    let mut t = 0;
    for cw in [0x00u16, 0x06, 0x07, 0x0f] {
        let mut pdi = vec![0u8; 38];
        for (i, torque) in [(0usize, 300i16), (1, -500)] {
            let o = 28 + 5 * i;
            pdi[o..o + 2].copy_from_slice(&cw.to_le_bytes());
            pdi[o + 2..o + 4].copy_from_slice(&torque.to_le_bytes());
            pdi[o + 4] = 10;
        }
        t += 1_000_000;
        one(&mut r, t, LRW, 0, pdi);
    }
    torques.lock().unwrap().clear();
    r.tick(t + 2_500_000);
    let steps = torques.lock().unwrap().clone();
    let total: f64 = steps.iter().map(|(_, dt)| dt).sum();
    assert!(
        (total - 2.5e-3).abs() < 1e-12,
        "2.5 ms integrated: {steps:?}"
    );
    assert!(
        steps.iter().all(|(_, dt)| *dt <= 1e-3 + 1e-15),
        "sub-steps of at most 1 ms"
    );
    // 300 and -500 per mille of 10 Nm; the third joint has no drive.
    assert_eq!(steps[0].0, [3.0, -5.0, 0.0]);
    assert_eq!(*enabled.lock().unwrap(), [true, true, false]);
    let too_few = vec![Esc::new(
        0,
        1,
        Drive::new(DriveConfig::default(), 1),
        SiiImage::servo_drive(
            SiiIdentity {
                vendor_id: 1,
                product_code: 2,
                revision: 3,
                serial: 1,
            },
            0,
        ),
    )];
    let small = RecordingArm {
        dof: 0,
        torques,
        enabled,
    };
    assert!(Ring::new(too_few, Box::new(small)).is_err());
}

#[test]
fn a_cut_ring_answers_only_up_to_the_cut_and_the_cut_off_subdevices_keep_running() {
    let mut r = ring(3);
    assign_addresses(&mut r, 3);
    let dl = |r: &mut Ring, a: u16| {
        let (d, _) = one(r, 0, FPRD, fp(a, 0x0110), vec![0; 2]);
        u16::from_le_bytes([d[0], d[1]])
    };
    assert_ne!(dl(&mut r, 0x1000) & 0x0020, 0, "port 1 link");
    r.cut_before(1);
    assert_eq!(one(&mut r, 0, BRD, 0, vec![0]).1, 1);
    assert_eq!(one(&mut r, 0, FPRD, fp(0x1002, 0x0010), vec![0; 2]).1, 0);
    assert_eq!(dl(&mut r, 0x1000) & 0x0020, 0, "port 1 closed at the cut");
    r.cut_before(3);
    assert_eq!(one(&mut r, 0, BRD, 0, vec![0]).1, 3);
    assert_ne!(dl(&mut r, 0x1000) & 0x0020, 0);
}

/// One SubDevice at 0x1000 to OP in DC synchronous operation, SYNC0 every 1 ms from system
/// time + 10 ms.
fn to_op_dc_synchronous(r: &mut Ring) {
    use crate::od::WriteSource;
    assign_addresses(r, 1);
    to_pre_op(r, 0x1000);
    let pre_op = WriteSource::Sdo { pre_op: true };
    let drive = r.device_mut(0).unwrap().drive_mut();
    drive
        .write_object(0x1c32, 1, &2u16.to_le_bytes(), pre_op)
        .unwrap();
    // Sync mode 2 without SYNC0 running: SAFE-OP is refused.
    one(
        r,
        0,
        FPWR,
        fp(0x1000, 0x0810),
        sm_config(sii::PD_OUT_START, 5, 0x64, true),
    );
    one(
        r,
        0,
        FPWR,
        fp(0x1000, 0x0818),
        sm_config(sii::PD_IN_START, 14, 0x20, true),
    );
    request_state(r, 0x1000, 4);
    let (code, _) = one(r, 0, FPRD, fp(0x1000, 0x0134), vec![0; 2]);
    assert_eq!(u16::from_le_bytes([code[0], code[1]]), 0x0030);
    request_state(r, 0x1000, 0x12);
    // SYNC0 every 1 ms from system time + 10 ms.
    let (st, _) = one(r, 0, FPRD, fp(0x1000, 0x0910), vec![0; 8]);
    let start = u64::from_le_bytes(st.try_into().unwrap()) + 10_000_000;
    one(r, 0, FPWR, fp(0x1000, 0x0990), start.to_le_bytes().to_vec());
    one(
        r,
        0,
        FPWR,
        fp(0x1000, 0x09a0),
        1_000_000u32.to_le_bytes().to_vec(),
    );
    one(r, 0, FPWR, fp(0x1000, 0x0981), vec![0x03]);
    to_op(r, 0x1000, 0, 14, 0);
}

#[test]
fn in_dc_synchronous_mode_outputs_take_effect_and_inputs_are_sampled_at_sync0() {
    let mut r = ring(1);
    to_op_dc_synchronous(&mut r);
    assert!(r.next_sync0_in(0).unwrap() > 9_000_000);
    // Outputs in one frame just after a pulse; the drive takes them at the next pulse.
    let frame = |r: &mut Ring, t: u64, cw: u16| {
        let mut pdi = vec![0u8; 19];
        pdi[14..16].copy_from_slice(&cw.to_le_bytes());
        pdi[16..18].copy_from_slice(&100i16.to_le_bytes());
        pdi[18] = 10;
        one(r, t, LRW, 0, pdi).0
    };
    let mut t = 10_100_000;
    for cw in [0x00u16, 0x06, 0x07, 0x0f] {
        frame(&mut r, t, cw);
        t += 1_000_000;
        r.tick(t);
    }
    assert_eq!(r.devices()[0].drive().torque_actual_permille(), 100);
    let sw = r.devices()[0].drive().statusword();
    assert_eq!(sw & 0x6f, 0x27);
    // A new controlword right after a pulse: nothing changes until the next pulse, and the
    // inputs still show the sample of the last pulse.
    let inputs = frame(&mut r, t + 100_000, 0x07);
    assert_eq!(u16::from_le_bytes([inputs[0], inputs[1]]) & 0x6f, 0x27);
    r.tick(t + 500_000);
    assert_eq!(
        r.devices()[0].drive().power_state(),
        crate::cia402::PowerState::OperationEnabled
    );
    r.tick(t + 1_000_000);
    assert_eq!(
        r.devices()[0].drive().power_state(),
        crate::cia402::PowerState::SwitchedOn
    );
    assert!(r.devices()[0].status().sync0_events >= 4);
}

#[test]
fn a_sync0_pulse_handled_late_applies_the_new_torque_from_its_nominal_time() {
    use crate::drive::{Drive, DriveConfig};
    use crate::sii::{SiiIdentity, SiiImage};
    let torques: Steps = Default::default();
    let arm = RecordingArm {
        dof: 1,
        torques: torques.clone(),
        enabled: Default::default(),
    };
    let id = SiiIdentity {
        vendor_id: 1,
        product_code: 2,
        revision: 3,
        serial: 1,
    };
    let device = Esc::new(
        0,
        1,
        Drive::new(DriveConfig::default(), 1),
        SiiImage::servo_drive(id, 0),
    );
    let mut r = Ring::new(vec![device], Box::new(arm)).unwrap();
    to_op_dc_synchronous(&mut r);
    let frame = |r: &mut Ring, t: u64, cw: u16, torque: i16| {
        let mut pdi = vec![0u8; 19];
        pdi[14..16].copy_from_slice(&cw.to_le_bytes());
        pdi[16..18].copy_from_slice(&torque.to_le_bytes());
        pdi[18] = 10;
        one(r, t, LRW, 0, pdi);
    };
    // Enabled with 100 per mille (1 Nm), every pulse handled 100 us late.
    let mut t = 10_100_000;
    for cw in [0x00u16, 0x06, 0x07, 0x0f] {
        frame(&mut r, t, cw, 100);
        t += 1_000_000;
        r.tick(t);
    }
    assert_eq!(r.devices()[0].drive().torque_actual_permille(), 100);
    let pulse = t + r.next_sync0_in(t).unwrap();
    frame(&mut r, pulse - 500_000, 0x0f, 500);
    torques.lock().unwrap().clear();
    // The pulse handled 400 us late: 5 Nm from the pulse on, not from its handling.
    r.tick(pulse + 400_000);
    let steps = torques.lock().unwrap().clone();
    let at = |tau: f64| -> f64 {
        steps
            .iter()
            .filter(|(t, _)| t[0] == tau)
            .map(|(_, dt)| dt)
            .sum()
    };
    assert!((at(1.0) - 0.5e-3).abs() < 1e-12, "{steps:?}");
    assert!((at(5.0) - 0.4e-3).abs() < 1e-12, "{steps:?}");
    assert_eq!(steps.last().unwrap().0, [5.0]);
}

#[test]
fn a_reference_time_write_steers_the_clock_onto_the_reference() {
    let mut r = ring(3);
    assign_addresses(&mut r, 3);
    // FRMW from the reference (0x1000): the others take its time; afterwards their difference,
    // corrected by the delay, is zero.
    for sd in 1..3u16 {
        one(
            &mut r,
            0,
            FPWR,
            fp(0x1000 + sd, 0x0928),
            (u32::from(sd) * 150).to_le_bytes().to_vec(),
        );
    }
    one(&mut r, 1_000, FRMW, fp(0x1000, 0x0910), vec![0; 8]);
    let (before, _) = one(&mut r, 0, FPRD, fp(0x1002, 0x092c), vec![0; 4]);
    assert!(
        u32::from_le_bytes(before.try_into().unwrap()) & 0x7fff_ffff > 1_000_000_000,
        "a second and more apart at first"
    );
    let (d, _) = one(&mut r, 2_000, FRMW, fp(0x1000, 0x0910), vec![0; 8]);
    assert_ne!(d, vec![0; 8]);
    for sd in 1..3u16 {
        let (diff, _) = one(&mut r, 0, FPRD, fp(0x1000 + sd, 0x092c), vec![0; 4]);
        let diff = u32::from_le_bytes(diff.try_into().unwrap());
        assert!(
            diff & 0x7fff_ffff <= 1,
            "SubDevice {sd}: difference {diff:#x} after steering"
        );
    }
}

#[test]
fn sync_managers_configured_beyond_memory_do_not_crash_the_emulator() {
    let mut r = ring(1);
    assign_addresses(&mut r, 1);
    to_pre_op(&mut r, 0x1000);
    to_op(&mut r, 0x1000, 0, 14, 0);
    // Disable SM2/SM3, move them to the end of the address space, enable again.
    for (sm, start, control) in [(0x0810u16, 0xfff0u16, 0x64u8), (0x0818, 0xff80, 0x20)] {
        one(&mut r, 0, FPWR, fp(0x1000, sm + 6), vec![0]);
        let config = sm_config(start, 15, control, true);
        one(&mut r, 0, FPWR, fp(0x1000, sm), config);
    }
    let (_, wkc) = one(&mut r, 0, FPWR, fp(0x1000, 0xfff0), vec![0x0f; 15]);
    assert_eq!(wkc, 1, "a write beyond memory counts and is dropped");
    let (d, wkc) = one(&mut r, 1_000_000, FPRD, fp(0x1000, 0xff80), vec![0xee; 15]);
    assert_eq!((d, wkc), (vec![0; 15], 1), "beyond memory reads as zero");
    // Same for the mailboxes, shrunk below a header: requests are answered with errors.
    for (sm, start, control) in [(0x0800u16, 0x2ffcu16, 0x26u8), (0x0808, 0x2ff0, 0x22)] {
        one(&mut r, 0, FPWR, fp(0x1000, sm + 6), vec![0]);
        let config = sm_config(start, 8, control, true);
        one(&mut r, 0, FPWR, fp(0x1000, sm), config);
    }
    one(&mut r, 0, FPWR, fp(0x1000, 0x2ffc), vec![0xff; 8]);
    assert_eq!(r.devices()[0].status().mailbox_errors, 1);
}

#[test]
fn a_read_that_is_not_served_leaves_the_datagram_as_it_was() {
    let mut r = ring(1);
    assign_addresses(&mut r, 1);
    to_pre_op(&mut r, 0x1000);
    let (d, wkc) = one(
        &mut r,
        0,
        FPRD,
        fp(0x1000, sii::MBX_IN_START),
        vec![0xa5; 16],
    );
    assert_eq!((d, wkc), (vec![0xa5; 16], 0));
}

/// A small deterministic generator (xorshift64*), so the test needs no dependency.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
}

#[test]
fn random_datagrams_and_random_bytes_never_panic() {
    for seed in 1..=8u64 {
        random_frames(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    }
}

fn random_frames(seed: u64) {
    let mut rng = Rng(seed);
    let mut r = ring(3);
    assign_addresses(&mut r, 3);
    for (i, addr) in [0x1000u16, 0x1001, 0x1002].into_iter().enumerate() {
        to_pre_op(&mut r, addr);
        to_op(&mut r, addr, 14 * i as u32, 42 + 5 * i as u32, 0);
    }
    let mut t = 0u64;
    for _ in 0..20_000 {
        t += rng.next() % 2_000_000;
        let n = 1 + rng.next() as usize % 3;
        let datagrams: Vec<(u8, u32, Vec<u8>)> = (0..n)
            .map(|_| {
                let cmd = (rng.next() % 16) as u8;
                // Mostly registers and process RAM of the addressed SubDevices.
                let station = 0x1000 + (rng.next() % 4) as u32;
                let register = (rng.next() % 0x3100) as u32;
                let address = match cmd {
                    10..=12 => (rng.next() % 128) as u32,
                    1..=3 | 13 => (rng.next() % 4) as u32 | register << 16,
                    _ => station | register << 16,
                };
                let len = (rng.next() % 140) as usize;
                let data = (0..len).map(|_| rng.next() as u8).collect();
                (cmd, address, data)
            })
            .collect();
        let mut f = build(&datagrams);
        if rng.next() % 8 == 0 {
            // Corrupt a byte anywhere, headers included.
            let at = rng.next() as usize % f.len();
            f[at] = rng.next() as u8;
        }
        let _ = r.process_frame(&mut f, t);
        if rng.next() % 16 == 0 {
            r.tick(t);
        }
    }
    assert!(r.counters().frames > 15_000);
    assert!(r.counters().malformed > 0);
}
