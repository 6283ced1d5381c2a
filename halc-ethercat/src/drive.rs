//! [`EthercatDrive`]: the ring of CiA 402 drives as a halc [`Drive`]. Every period one
//! process-data exchange: the controlwords and target torques out, statuswords, positions,
//! velocities, torques and error codes in; drive and bus faults become [`DriveFault`]s whose
//! codes ([`fault_code`]) [`Drive::describe_fault`] turns into the joint, the SubDevice and the
//! error code.
//!
//! The exchange runs on the serving thread and allocates nothing: the frames are ethercrab's
//! static storage, the buffers fixed; the process image's lock is uncontended (only this
//! thread touches the ring once it is up).

use std::time::{Duration, Instant};

use ethercrab::SubDeviceState;
use halc::contract::MAX_DOF;
use halc::drive::{CycleTime, Drive, DriveFault, FieldbusCycle};

use crate::bring_up::{with_group, OpGroup, Ring};
use crate::bus_config::BusConfig;
use crate::cia402::{error_code_name, next_controlword, PowerState, Target};
use crate::link::LinkError;
use crate::pdo::{Inputs, Outputs};

/// [`DriveFault::code`]s of the bridge.
pub mod fault_code {
    /// A drive in CiA 402 Fault: `DRIVE | joint index << 16 | error code 0x603F`.
    pub const DRIVE: u32 = 0x0D00_0000;
    /// The interface refuses frames (link down, interface gone).
    pub const LINK_DOWN: u32 = 0xEC00_0001;
    /// No good exchange within `link_loss_ms`.
    pub const FRAME_TIMEOUT: u32 = 0xEC00_0002;
    /// The working counter was not the expected one (a SubDevice did not process the frame).
    pub const WORKING_COUNTER: u32 = 0xEC00_0003;
    /// A SubDevice left OP: `NOT_OP | joint index`.
    pub const NOT_OP: u32 = 0xEC00_0100;
    /// ethercrab refused the exchange.
    pub const EXCHANGE: u32 = 0xEC00_0004;
    /// The drives did not reach Operation enabled within `enable_timeout_ms`.
    pub const ENABLE_TIMEOUT: u32 = 0xEC00_0005;
    /// A fault reset did not clear the fault within `enable_timeout_ms`.
    pub const RESET_FAILED: u32 = 0xEC00_0006;

    /// The CiA 402 fault code of joint index `joint`.
    pub fn drive(joint: usize, error_code: u16) -> u32 {
        DRIVE | (joint as u32) << 16 | u32::from(error_code)
    }
}

/// The last fault's circumstances, for [`Drive::describe_fault`].
#[derive(Debug, Clone, Copy, Default)]
struct FaultDetail {
    working_counter: u16,
    al_state: u8,
}

/// The drives of one ring as a [`Drive`].
pub struct EthercatDrive {
    ring: Ring,
    dof: usize,
    exchange_timeout: Duration,
    link_loss: Duration,
    enable_timeout: Duration,
    period: Duration,
    target: Target,
    outputs: [Outputs; MAX_DOF],
    inputs: [Inputs; MAX_DOF],
    bus: FieldbusCycle,
    last_good: Instant,
    /// A latched bus fault (cleared by a successful fault reset).
    bus_fault: Option<u32>,
    detail: FaultDetail,
    watchdog_armed: bool,
    lost_exchanges: u64,
}

/// Counters of the bridge's exchanges, for its status line and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ExchangeCounters {
    /// Exchanges that got no answer in time (tolerated up to `link_loss_ms`).
    pub lost: u64,
    /// Frames sent, received, unmatched (see [`crate::link::LinkCounters`]).
    pub link: crate::link::LinkCounters,
}

impl EthercatDrive {
    /// The drive over a ring brought up for `config`, exchanging every `period`. Does one
    /// exchange so that the first state is the drives' own.
    pub fn new(ring: Ring, config: &BusConfig, period: Duration) -> Result<Self, DriveFault> {
        let dof = ring.joints.len();
        let mut drive = Self {
            ring,
            dof,
            exchange_timeout: Duration::from_micros(u64::from(config.exchange_timeout_us)),
            link_loss: Duration::from_millis(u64::from(config.link_loss_ms)),
            enable_timeout: Duration::from_millis(u64::from(config.enable_timeout_ms)),
            period,
            target: Target::Disabled,
            outputs: [Outputs::default(); MAX_DOF],
            inputs: [Inputs::default(); MAX_DOF],
            bus: FieldbusCycle::ZERO,
            last_good: Instant::now(),
            bus_fault: None,
            detail: FaultDetail::default(),
            watchdog_armed: false,
            lost_exchanges: 0,
        };
        drive.bus.expected_working_counter = u32::from(drive.ring.expected_working_counter);
        // A first answer within the start-up link loss allowance.
        let deadline = Instant::now() + drive.link_loss.max(Duration::from_millis(100));
        loop {
            match drive.exchange(&[0.0; MAX_DOF]) {
                Ok(true) => break,
                Ok(false) if Instant::now() < deadline => std::thread::sleep(period),
                Ok(false) => {
                    return Err(DriveFault {
                        code: fault_code::FRAME_TIMEOUT,
                    })
                }
                Err(f) => return Err(f),
            }
        }
        Ok(drive)
    }

    /// Counters so far.
    pub fn counters(&self) -> ExchangeCounters {
        ExchangeCounters {
            lost: self.lost_exchanges,
            link: self.ring.link.counters(),
        }
    }

    /// One exchange with `tau` [Nm] (applied only to drives in Operation enabled while the
    /// target is [`Target::Enabled`]). `Ok(false)`: no answer in time (tolerated).
    fn exchange(&mut self, tau: &[f64]) -> Result<bool, DriveFault> {
        let md = self.ring.maindevice;
        for (j, &tau_j) in tau.iter().enumerate().take(self.dof) {
            let io = self.ring.joints[j];
            let statusword = self.inputs[j].statusword;
            let controlword =
                next_controlword(statusword, self.target, self.outputs[j].controlword);
            let torque = if self.target == Target::Enabled
                && PowerState::of(statusword) == PowerState::OperationEnabled
            {
                io.scaling.torque_permille(tau_j)
            } else {
                0
            };
            self.outputs[j] = Outputs {
                controlword,
                target_torque: torque,
            };
            self.bus.controlword[j] = controlword;
            self.bus.target_torque[j] = i32::from(torque);
        }
        self.write_outputs();
        let t0 = Instant::now();
        let answer = match &self.ring.group {
            OpGroup::Free(g) => self
                .ring
                .link
                .run(g.tx_rx(md), self.exchange_timeout)
                .map(|r| r.map(|r| (r.working_counter, states(&r.subdevice_states)))),
            OpGroup::Dc(g) => self
                .ring
                .link
                .run(g.tx_rx_dc(md), self.exchange_timeout)
                .map(|r| r.map(|r| (r.working_counter, states(&r.subdevice_states)))),
        };
        let (wkc, al) = match answer {
            Ok(Ok(a)) => a,
            Err(LinkError::Send(_) | LinkError::Receive(_)) => {
                return Err(self.latch(fault_code::LINK_DOWN));
            }
            Err(LinkError::Timeout(_)) | Ok(Err(_)) => {
                self.lost_exchanges += 1;
                self.bus.working_counter = 0;
                self.bus.round_trip_ns = 0;
                if self.last_good.elapsed() > self.link_loss {
                    let code = match answer {
                        Ok(Err(_)) => fault_code::EXCHANGE,
                        _ => fault_code::FRAME_TIMEOUT,
                    };
                    return Err(self.latch(code));
                }
                return Ok(false);
            }
        };
        self.bus.round_trip_ns = t0.elapsed().as_nanos() as u64;
        self.bus.working_counter = u32::from(wkc);
        self.last_good = Instant::now();
        self.read_inputs(&al);
        if wkc != self.ring.expected_working_counter {
            self.detail.working_counter = wkc;
            return Err(self.latch(fault_code::WORKING_COUNTER));
        }
        for j in 0..self.dof {
            let state = al.0[self.ring.joints[j].index];
            if state != 8 {
                self.detail.al_state = state;
                return Err(self.latch(fault_code::NOT_OP | j as u32));
            }
        }
        Ok(true)
    }

    /// The first joint whose drive is in CiA 402 Fault (or its reaction), as a fault code.
    /// Reported while the drive reports it; not latched here (the server latches).
    fn drive_fault(&self) -> Option<DriveFault> {
        let j = (0..self.dof).find(|&j| PowerState::of(self.inputs[j].statusword).is_fault())?;
        Some(DriveFault {
            code: fault_code::drive(j, self.inputs[j].error_code),
        })
    }

    fn latch(&mut self, code: u32) -> DriveFault {
        if self.bus_fault.is_none() {
            self.bus_fault = Some(code);
        }
        DriveFault {
            code: self.bus_fault.unwrap_or(code),
        }
    }

    fn write_outputs(&mut self) {
        let md = self.ring.maindevice;
        for j in 0..self.dof {
            let index = self.ring.joints[j].index;
            let o = self.outputs[j];
            let sd = with_group!(&self.ring.group, g => g
                .subdevice(md, index)
                .map(|sd| o.encode(&mut sd.outputs_raw_mut())));
            debug_assert!(sd.is_ok(), "the joint's SubDevice was found at bring-up");
        }
    }

    fn read_inputs(&mut self, al: &AlStates) {
        let md = self.ring.maindevice;
        for j in 0..self.dof {
            let index = self.ring.joints[j].index;
            let decoded = with_group!(&self.ring.group, g => g
                .subdevice(md, index)
                .map(|sd| Inputs::decode(&sd.inputs_raw())));
            if let Ok(i) = decoded {
                self.inputs[j] = i;
                self.bus.statusword[j] = i.statusword;
                self.bus.error_code[j] = i.error_code;
                self.bus.position_counts[j] = i.position_counts;
                self.bus.velocity_counts_s[j] = i.velocity_counts_s;
                self.bus.torque_actual[j] = i32::from(i.torque_actual);
            }
            self.bus.al_status[j] = u16::from(al.0[index]);
        }
    }

    /// Exchanges every period until `done` holds for the inputs (or the timeout).
    fn exchange_until(&mut self, done: impl Fn(&Self) -> bool) -> Result<bool, DriveFault> {
        let deadline = Instant::now() + self.enable_timeout;
        loop {
            self.exchange(&[0.0; MAX_DOF])?;
            if done(self) {
                return Ok(true);
            }
            if Instant::now() >= deadline {
                return Ok(false);
            }
            std::thread::sleep(self.period);
        }
    }

    fn all_in(&self, state: PowerState) -> bool {
        (0..self.dof).all(|j| PowerState::of(self.inputs[j].statusword) == state)
    }

    /// Writes `value` to `register` of the SubDevice at ring position `index` (one exchange).
    fn register_write(
        &mut self,
        index: usize,
        register: u16,
        value: u16,
    ) -> Result<(), DriveFault> {
        let md = self.ring.maindevice;
        let timeout = self.enable_timeout;
        let written = with_group!(&self.ring.group, g => match g.subdevice(md, index) {
            Ok(sd) => self.ring.link.run(sd.register_write(register, value), timeout).map(|r| r.is_ok()),
            Err(_) => Ok(false),
        });
        let code = match written {
            Ok(true) => return Ok(()),
            Ok(false) => fault_code::EXCHANGE,
            Err(_) => fault_code::LINK_DOWN,
        };
        Err(DriveFault { code })
    }

    /// Writes the configured process data watchdog (0x0420) to every joint's SubDevice.
    fn arm_watchdog(&mut self) -> Result<(), DriveFault> {
        for j in 0..self.dof {
            let value = self.ring.watchdog_value;
            if let Err(f) = self.register_write(self.ring.joints[j].index, 0x0420, value) {
                return Err(self.latch(f.code));
            }
        }
        self.watchdog_armed = true;
        Ok(())
    }

    /// Acknowledges an AL error and requests OP (AL control 0x0120 = 0x18) on every joint's
    /// SubDevice not in OP.
    fn recover_op(&mut self) -> Result<(), DriveFault> {
        for j in 0..self.dof {
            if self.bus.al_status[j] != 8 {
                self.register_write(self.ring.joints[j].index, 0x0120, 0x0018)?;
            }
        }
        Ok(())
    }
}

/// AL state per SubDevice (ring order) of one exchange's state checks.
struct AlStates([u8; crate::bring_up::MAX_SUBDEVICES]);

fn states(s: &[SubDeviceState]) -> AlStates {
    let mut out = [0u8; crate::bring_up::MAX_SUBDEVICES];
    for (o, st) in out.iter_mut().zip(s) {
        *o = match *st {
            SubDeviceState::None => 0,
            SubDeviceState::Init => 1,
            SubDeviceState::PreOp => 2,
            SubDeviceState::Bootstrap => 3,
            SubDeviceState::SafeOp => 4,
            SubDeviceState::Op => 8,
            SubDeviceState::Other(v) => v,
        };
    }
    AlStates(out)
}

fn al_state_name(state: u8) -> &'static str {
    match state {
        0 => "no answer",
        1 => "INIT",
        2 => "PRE-OP",
        3 => "BOOT",
        4 => "SAFE-OP",
        8 => "OP",
        _ => "an unknown state",
    }
}

impl Drive for EthercatDrive {
    fn dof(&self) -> usize {
        self.dof
    }

    fn read(&mut self, _time: &CycleTime, q: &mut [f64], qd: &mut [f64]) -> Result<(), DriveFault> {
        for j in 0..self.dof {
            let s = self.ring.joints[j].scaling;
            q[j] = s.position_rad(self.inputs[j].position_counts);
            qd[j] = s.velocity_rad_s(self.inputs[j].velocity_counts_s);
        }
        match self.bus_fault {
            Some(code) => Err(DriveFault { code }),
            None => Ok(()),
        }
    }

    fn write(&mut self, _time: &CycleTime, tau: &[f64]) -> Result<(), DriveFault> {
        if let Some(code) = self.bus_fault {
            // Keep the drives fed (torque 0) while the link allows, so their watchdogs hold.
            let _ = self.exchange(&[0.0; MAX_DOF]);
            return Err(DriveFault { code });
        }
        self.exchange(tau)?;
        match self.drive_fault() {
            Some(fault) => Err(fault),
            None => Ok(()),
        }
    }

    fn enable(&mut self) -> Result<(), DriveFault> {
        if let Some(code) = self.bus_fault {
            return Err(DriveFault { code });
        }
        if !self.watchdog_armed {
            self.arm_watchdog()?;
        }
        self.target = Target::Enabled;
        if self.exchange_until(|d| d.all_in(PowerState::OperationEnabled))? {
            Ok(())
        } else {
            self.target = Target::Disabled;
            Err(DriveFault {
                code: fault_code::ENABLE_TIMEOUT,
            })
        }
    }

    fn disable(&mut self) -> Result<(), DriveFault> {
        self.target = Target::Disabled;
        // Torque off now rather than at the next period; a failing link is reported by write.
        let _ = self.exchange(&[0.0; MAX_DOF]);
        Ok(())
    }

    fn fault_reset(&mut self) -> Result<(), DriveFault> {
        if self.bus_fault.is_some() {
            // A link that is back, SubDevices that dropped out of OP: acknowledge and request OP.
            self.recover_op()?;
            self.bus_fault = None;
            self.last_good = Instant::now();
            if !self.exchange_until(|d| d.bus.al_status[..d.dof].iter().all(|&s| s == 8))? {
                return Err(self.latch(fault_code::RESET_FAILED));
            }
        }
        self.target = Target::FaultReset;
        let cleared = self.exchange_until(|d| {
            (0..d.dof).all(|j| !PowerState::of(d.inputs[j].statusword).is_fault())
        });
        self.target = Target::Disabled;
        match cleared {
            Ok(true) => Ok(()),
            Ok(false) => Err(DriveFault {
                code: fault_code::RESET_FAILED,
            }),
            Err(f) => Err(f),
        }
    }

    fn fieldbus(&self) -> Option<&FieldbusCycle> {
        Some(&self.bus)
    }

    fn describe_fault(&self, code: u32, out: &mut dyn core::fmt::Write) -> core::fmt::Result {
        let joint_of = |j: usize| {
            (
                j + 1,
                self.ring.joints.get(j).map_or(0, |io| io.index),
                self.ring.joints.get(j).map_or(0, |io| io.station_address),
            )
        };
        match code {
            c if c & 0xff00_0000 == fault_code::DRIVE => {
                let j = ((c >> 16) & 0xff) as usize;
                let error = (c & 0xffff) as u16;
                let (n, pos, _) = joint_of(j);
                write!(out, "joint {n} (SubDevice {pos}): error {error:#06x}")?;
                if let Some(name) = error_code_name(error) {
                    write!(out, " ({name})")?;
                }
                Ok(())
            }
            c if c & 0xffff_ff00 == fault_code::NOT_OP => {
                let (n, pos, addr) = joint_of((c & 0xff) as usize);
                write!(
                    out,
                    "EtherCAT: joint {n}'s SubDevice {pos} ({addr:#06x}) left OP ({})",
                    al_state_name(self.detail.al_state)
                )
            }
            fault_code::LINK_DOWN => write!(out, "EtherCAT: link down (the interface refuses frames)"),
            fault_code::FRAME_TIMEOUT => write!(out, "EtherCAT: no answer for {} ms (frame timeout)", self.link_loss.as_millis()),
            fault_code::WORKING_COUNTER => write!(
                out,
                "EtherCAT: working counter {} instead of {} (a SubDevice did not process the frame)",
                self.detail.working_counter, self.ring.expected_working_counter
            ),
            fault_code::EXCHANGE => write!(out, "EtherCAT: the process data exchange failed"),
            fault_code::ENABLE_TIMEOUT => write!(out, "EtherCAT: drives not in Operation enabled after {} ms", self.enable_timeout.as_millis()),
            fault_code::RESET_FAILED => write!(out, "EtherCAT: fault reset did not clear the fault"),
            c => write!(out, "drive fault {c:#06x}"),
        }
    }
}

impl Drop for EthercatDrive {
    /// Leaves the drives in Switch on disabled (power stage off) so that the process data
    /// watchdog that follows the bridge's end finds nothing to stop.
    fn drop(&mut self) {
        self.target = Target::Disabled;
        for _ in 0..3 {
            for j in 0..self.dof {
                self.outputs[j] = Outputs {
                    controlword: crate::cia402::controlword::DISABLE_VOLTAGE,
                    target_torque: 0,
                };
            }
            self.write_outputs();
            let md = self.ring.maindevice;
            let _ = match &self.ring.group {
                OpGroup::Free(g) => self
                    .ring
                    .link
                    .run(g.tx_rx(md), self.exchange_timeout)
                    .map(drop),
                OpGroup::Dc(g) => self
                    .ring
                    .link
                    .run(g.tx_rx_dc(md), self.exchange_timeout)
                    .map(drop),
            };
            std::thread::sleep(self.period);
        }
    }
}
