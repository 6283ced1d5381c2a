//! Emulated EtherCAT CiA 402 servo drives for halc's test rig (issue 16).
//!
//! A ring of SubDevices that answers EtherCAT frames on a raw Ethernet interface (one end of a
//! veth pair): each SubDevice is an emulated ESC (registers, SII, sync managers, FMMUs, DC time
//! registers, process data watchdog, CoE mailbox) in front of a CiA 402 drive in cyclic
//! synchronous torque mode driving one joint. Test infrastructure, not part of halc's API; see
//! the crate README for what is and is not emulated.
//!
//! The path of a frame: [`socket`] receives it, [`frame`] validates it, [`ring`] passes each
//! datagram through every [`esc::Esc`], which uses [`fmmu`], [`sii`] and [`coe`]; behind each
//! ESC sits a [`drive::Drive`] with its [`od`] (object dictionary) and [`cia402`] state machine;
//! the ring owns the arm ([`joint::ArmModel`]) the drives move, halc's own in [`halc_arm`].
//! [`emulator`] is the process loop, [`control`] its command channel.

pub mod cia402;
pub mod coe;
pub mod control;
pub mod drive;
pub mod emulator;
pub mod esc;
pub mod fmmu;
pub mod frame;
pub mod halc_arm;
pub mod joint;
pub mod od;
pub use halc_ecat_rig as rig;
pub mod ring;
pub mod sii;
pub mod socket;
