//! halc's EtherCAT drive bridge: CiA 402 servo drives in cyclic synchronous torque mode behind
//! the halc drive contract, one SubDevice per joint. The `halc-ethercat` binary brings the ring
//! up ([`bring_up`]) as its bus config ([`bus_config`]) says and serves [`EthercatDrive`] on
//! halc's drive runner, which does the contract, the RT set-up, the MCAP log (with
//! `/plant/fieldbus`), the status line and the live view.
//!
//! The path of a period: the runner's tick -> [`EthercatDrive`]'s write ([`cia402`]
//! controlwords, [`pdo`] scaling) -> one exchange over [`link`] on [`raw_socket`] -> the inputs
//! -> the next state. See `docs/drive-ethercat.md`.

pub mod bring_up;
pub mod bus_config;
pub mod cia402;
pub mod drive;
pub mod link;
pub mod pdo;
pub mod raw_socket;

pub use bring_up::{bring_up, BringUpError, Ring};
pub use bus_config::{BusConfig, BusConfigError};
pub use drive::{fault_code, EthercatDrive};
