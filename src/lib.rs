//! halc: a real-time hybrid adaptive and learning controller for robot arms.
//!
//! This crate is the real-time core, what a drive author or an embedder links. The tools on top
//! of it (launch, replay, report, plot, compare, bench) and the `halc` command line are the
//! `halc-tools` crate (`tools/`).
//!
//! The module map follows the data flow of one control cycle:
//!
//! - [`model`]: arm dynamics (`M`, `C`, `G`, the regressor `Y`) and the RK4 integrator.
//! - [`trajectory`]: per-joint periodic desired trajectories.
//! - [`control`]: the control law (hybrid and comparison variants); pure, allocation-free.
//! - [`config`]: the TOML schema and its validation.
//! - [`change`]: online changes of a running controller's parameters, validated like the config.
//! - [`experiment`]: the one mapping from a validated config to law, trajectory, plant and loop.
//! - [`fault`]: the kinds of fault that stop a run.
//! - [`sim`]: `halc sim`, the daemon's control cycle against the in-process simulated arm.
//! - [`summary`]: per-period metrics, the same code for runs and for logs.
//! - [`rt`]: clocks, the absolute-deadline periodic loop, RT set-up, timing statistics.
//! - [`contract`]: the iceoryx2 message types and service settings shared by controller and drive.
//! - [`drive`]: the `Drive` trait and the generic drive server (handshake, watchdog, validation).
//! - [`plant`]: the plant-sim process (simulated arm behind the drive server, recorded).
//! - [`record`]: the wait-free recording tap, the MCAP writer thread and the log reader.
//! - [`node`]: the controller: the pure control cycle and the daemon loop around it (`halc run`).

pub mod change;
pub mod config;
pub mod contract;
pub mod control;
pub mod drive;
pub mod error_text;
pub mod experiment;
pub mod fault;
pub mod live;
pub mod model;
pub mod node;
pub mod plant;
pub mod record;
pub mod rt;
pub mod sim;
pub mod summary;
pub mod trajectory;
