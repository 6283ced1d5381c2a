//! halc-tools: the tools on top of the real-time core (`halc`) and the `halc` command line.
//!
//! Nothing here runs in the control loop; the core does not depend on this crate.
//!
//! - [`launch`]: `halc launch`, plant-sim as a supervised child of the controller.
//! - [`replay`]: `halc replay`, recorded states fed back through the same control cycle.
//! - [`report`], [`plot`], [`compare`]: log consumers (`halc report`, `halc plot`) and the
//!   four-controller comparison (`halc compare`); [`foxglove`], the Foxglove layout for a
//!   log's joints (written by `halc plot`).
//! - [`model`]: `halc model`, what halc makes of a URDF (structure, parameters, dynamics at
//!   given states), to check it against another library.
//! - [`bench`](mod@bench): `halc bench`, the benchmark against the machine's own limits
//!   (`BENCHMARKS.md`).
//!
//! The `halc` binary (`src/main.rs`, `src/cli/`) parses the command line and calls these and the
//! core.

pub mod bench;
pub mod compare;
pub mod foxglove;
pub mod launch;
pub mod model;
pub mod plot;
pub mod replay;
pub mod report;
