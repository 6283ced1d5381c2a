//! `halc bench`: measures the product side by side with what the machine allows and writes
//! `BENCHMARKS.md`.
//!
//! Absolute times on a shared virtual machine vary from run to run, so every comparison is
//! measured in one run, one side right after the other, and reported as a ratio:
//!
//! 1. loop wake-up lateness of halc's [`halc::rt::PeriodicLoop`] vs `cyclictest` at the same
//!    interval, priority, CPU and sample count ([`lateness`]);
//! 2. state-to-torque round trip through iceoryx2 with the real endpoints and control cycle vs a
//!    bare iceoryx2 ping-pong of the same messages and waiting style ([`roundtrip`]);
//! 3. controller compute time per cycle ([`compute`]);
//! 4. simulated seconds per wall second: `halc sim` in-process and `halc launch --fast`
//!    ([`runs`]);
//! 5. loop lateness of a real-time `halc launch` with recording off, on, and on with the live
//!    view watched by two clients, in rounds, and record and live-view drops;
//! 6. optionally, resident memory of both processes over an N-minute real-time run;
//! 7. what the arm's size costs: compute, plant step, URDF kernels and speed at 2, 6 and 7
//!    joints ([`arms`]).
//!
//! [`run_bench`] measures and returns a [`BenchReport`]; [`render_markdown`] writes it up,
//! including the machine ([`MachineInfo`]) and what limits the figures on it.

pub mod arms;
pub mod compute;
pub mod dist;
pub mod drives;
pub mod lateness;
pub mod live_client;
pub mod machine;
mod markdown;
pub mod roundtrip;
pub mod runs;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use halc::config::PlantClock;
use halc::experiment::{Experiment, ExperimentError};
use halc::rt::{Percentiles, TimingSummary};
use serde::Serialize;
use thiserror::Error;

pub use dist::{Distribution, Ratios};
pub use machine::MachineInfo;
pub use markdown::{render_markdown, SECTION_HEADINGS};

use compute::{ComputeError, ComputeTimes};
use lateness::{CyclictestRun, HalcLoopRun, LatenessError, LatenessSetup};
use roundtrip::{ProductRoundTrip, RoundTripError};
use runs::{CrossProcessCycle, LaunchRun, LaunchSpec, RssSample, RunError, Speed};

/// What to run.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Short runs (about a minute in a debug build) instead of the full benchmark.
    pub quick: bool,
    /// Also run an N-minute real-time soak sampling resident memory.
    pub soak_minutes: Option<f64>,
    /// The `halc` executable to launch runs with (plant-sim must be next to it).
    pub halc_exe: PathBuf,
    /// Directory for the runs' configs and logs (deleted afterwards unless `keep_runs`).
    pub work_dir: PathBuf,
    /// Keep the runs' logs in `work_dir`.
    pub keep_runs: bool,
    /// URDF arm configs for section 7 (empty: [`arms::DEFAULT_ARM_CONFIGS`] that exist).
    pub arm_configs: Vec<PathBuf>,
    /// The CPU the lateness loops are pinned to (default: the last one).
    pub cpu: Option<usize>,
}

/// Sizes of the measurements (set by `quick`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BenchScale {
    /// Wake-ups per lateness loop (1 kHz).
    pub lateness_samples: u64,
    /// Also run cyclictest with its own system tuning.
    pub tuned_cyclictest: bool,
    /// Round trips per harness.
    pub round_trips: u64,
    /// Measured compute steps.
    pub compute_cycles: u64,
    /// Trajectory time of the speed runs [s].
    pub speed_duration_s: f64,
    /// Trajectory time of each real-time recording run [s].
    pub realtime_duration_s: f64,
    /// Rounds of section 5 (each runs recording off, on, and on with the live view).
    pub recording_rounds: usize,
    /// Trajectory time of each run of section 8 [s].
    pub drive_duration_s: f64,
    /// Rounds of section 8 (plant-sim, then the EtherCAT bridge).
    pub drive_rounds: usize,
}

impl BenchScale {
    /// The full benchmark (a few minutes) or the quick one (under a minute in debug).
    pub fn new(quick: bool) -> Self {
        if quick {
            // Enough samples for every figure to exist (the test suite runs it), no more.
            Self {
                lateness_samples: 1_000,
                tuned_cyclictest: false,
                round_trips: 1_000,
                compute_cycles: 10_000,
                speed_duration_s: 2.0,
                realtime_duration_s: 1.0,
                recording_rounds: 1,
                drive_duration_s: 1.0,
                drive_rounds: 1,
            }
        } else {
            Self {
                lateness_samples: 30_000,
                tuned_cyclictest: true,
                round_trips: 20_000,
                compute_cycles: 100_000,
                speed_duration_s: 120.0,
                realtime_duration_s: 15.0,
                recording_rounds: 3,
                drive_duration_s: 10.0,
                drive_rounds: 2,
            }
        }
    }
}

/// Section 1: halc's loop vs cyclictest.
#[derive(Debug, Clone, Serialize)]
pub struct LatenessSection {
    /// Interval, priority, CPU, samples.
    pub interval_us: u64,
    /// `SCHED_FIFO` priority of both.
    pub priority: i32,
    /// CPU both are pinned to.
    pub cpu: usize,
    /// halc's loop.
    pub halc: HalcLoopRun,
    /// cyclictest without its system tuning (`--default-system`), or why there is none.
    pub cyclictest: Result<CyclictestRun, String>,
    /// cyclictest with its own tuning (`/dev/cpu_dma_latency` = 0), if run.
    pub cyclictest_tuned: Option<Result<CyclictestRun, String>>,
}

/// Section 2: product vs bare round trip.
#[derive(Debug, Clone, Serialize)]
pub struct RoundTripSection {
    /// The product harness.
    pub product: ProductRoundTrip,
    /// The bare ping-pong [us].
    pub bare: Distribution,
    /// From the `--fast` run's logs, across the two processes (if it recorded).
    pub cross_process: Option<CrossProcessCycle>,
}

/// Section 4: simulated seconds per wall second.
#[derive(Debug, Clone, Serialize)]
pub struct SpeedSection {
    /// `halc sim` in-process.
    pub sim: Speed,
    /// `halc launch --fast` (recording on, the default), whole command.
    pub fast: Speed,
    /// `halc launch --fast --no-record`, whole command.
    pub fast_no_record: Speed,
    /// `halc launch --fast`, the controller loop alone (first wake-up to last publish, from its
    /// log), if it recorded.
    pub fast_loop_only: Option<Speed>,
    /// Records the `--fast` run's recorders dropped: controller, plant.
    pub fast_drops: (u64, Option<u64>),
}

/// One real-time `halc launch` in the recording comparison.
#[derive(Debug, Clone, Serialize)]
pub struct RealtimeRun {
    /// The command line.
    pub command: String,
    /// Its timing summary.
    pub timing: TimingSummary,
    /// Records the controller dropped.
    pub controller_drops: u64,
    /// Records the plant dropped (`None`: not recorded).
    pub plant_drops: Option<u64>,
    /// Wall time [s].
    pub wall_s: f64,
    /// The live view's figures, if it was on.
    pub live: Option<LiveFigures>,
}

/// What the live view delivered in one run.
#[derive(Debug, Clone, Serialize)]
pub struct LiveFigures {
    /// What each client received.
    pub clients: Vec<live_client::ClientFigures>,
    /// Messages the controller's server dropped for all its clients (queues, hand-off, socket),
    /// from its summary.
    pub dropped: u64,
}

/// One round of section 5: the three variants right after each other.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingRound {
    /// Recording off (`--no-record`).
    pub off: RealtimeRun,
    /// Recording on.
    pub on: RealtimeRun,
    /// Recording on and the live view watched by [`RecordingSection::live_clients`] clients.
    pub live: RealtimeRun,
}

/// Section 5: recording off, on, and on with the live view, in rounds whose order rotates (so
/// that no variant always runs first or last).
#[derive(Debug, Clone, Serialize)]
pub struct RecordingSection {
    /// The rounds, in the order run.
    pub rounds: Vec<RecordingRound>,
    /// Clients of the live-view runs.
    pub live_clients: usize,
}

impl RecordingSection {
    /// The median over the rounds of each lateness percentile of one variant.
    pub fn median_lateness(
        &self,
        variant: impl Fn(&RecordingRound) -> &RealtimeRun,
    ) -> Percentiles {
        let median = |f: &dyn Fn(&Percentiles) -> f64| {
            let mut v: Vec<f64> = self
                .rounds
                .iter()
                .map(|r| f(&variant(r).timing.lateness_us))
                .collect();
            v.sort_by(f64::total_cmp);
            match v.len() {
                0 => f64::NAN,
                n if n % 2 == 1 => v[n / 2],
                n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
            }
        };
        Percentiles {
            p50: median(&|p| p.p50),
            p99: median(&|p| p.p99),
            p999: median(&|p| p.p999),
            max: median(&|p| p.max),
        }
    }
}

/// Section 6: the soak.
#[derive(Debug, Clone, Serialize)]
pub struct SoakSection {
    /// Length of the run [min].
    pub minutes: f64,
    /// The run.
    pub run: RealtimeRun,
    /// Resident memory samples.
    pub samples: Vec<RssSample>,
}

/// Everything `halc bench` measured.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// The machine.
    pub machine: MachineInfo,
    /// Quick or full.
    pub quick: bool,
    /// Sizes of the measurements.
    pub scale: BenchScale,
    /// Wall time of the whole benchmark [s].
    pub wall_s: f64,
    /// 1. lateness.
    pub lateness: LatenessSection,
    /// 2. round trip.
    pub round_trip: RoundTripSection,
    /// 3. compute.
    pub compute: ComputeTimes,
    /// The controller's period and deadline budget [us] (for the compute ratios).
    pub period_us: f64,
    /// Deadline budget inside the period [us].
    pub deadline_us: f64,
    /// 4. speed.
    pub speed: SpeedSection,
    /// 5. recording.
    pub recording: RecordingSection,
    /// 6. soak, if asked for.
    pub soak: Option<SoakSection>,
    /// 7. arm size.
    pub arms: arms::ArmSection,
    /// 8. drives: plant-sim vs the EtherCAT bridge.
    pub drives: drives::DriveSection,
}

/// Why the benchmark failed.
#[derive(Debug, Error)]
pub enum BenchError {
    /// The benchmark's experiment could not be built.
    #[error("{0}")]
    Experiment(#[from] ExperimentError),
    /// The lateness loops failed.
    #[error("lateness: {0}")]
    Lateness(#[from] LatenessError),
    /// A round-trip harness failed.
    #[error("round trip: {0}")]
    RoundTrip(#[from] RoundTripError),
    /// The compute micro-benchmark failed.
    #[error("compute: {0}")]
    Compute(#[from] ComputeError),
    /// A product run failed.
    #[error("{0}")]
    Run(#[from] RunError),
    /// An arm config for section 7 could not be loaded.
    #[error("arm config {path}: {message}")]
    ArmConfig {
        /// The file.
        path: PathBuf,
        /// The config error.
        message: String,
    },
    /// The work directory could not be created.
    #[error("cannot create {path}: {source}")]
    WorkDir {
        /// The directory.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}

fn realtime_run(run: &LaunchRun) -> Result<RealtimeRun, RunError> {
    let live = (!run.live_clients.is_empty()).then(|| LiveFigures {
        clients: run.live_clients.clone(),
        dropped: run.json["live"]["clients"]
            .as_array()
            .map_or(0, |c| c.iter().filter_map(|c| c["dropped"].as_u64()).sum())
            + run.json["live"]["handoff_dropped"].as_u64().unwrap_or(0),
    });
    Ok(RealtimeRun {
        command: run.command.clone(),
        timing: run.timing.clone(),
        controller_drops: run.controller_drops,
        plant_drops: run.plant_drops()?,
        wall_s: run.wall_s,
        live,
    })
}

/// Clients watching the live view in section 5 (the issue's "recording + live view with 2
/// clients").
const LIVE_CLIENTS: usize = 2;

/// Runs the benchmark (see the module docs); progress goes to `tracing` at info.
pub fn run_bench(opts: &BenchOptions) -> Result<BenchReport, BenchError> {
    let started = Instant::now();
    let machine = MachineInfo::read();
    let scale = BenchScale::new(opts.quick);
    std::fs::create_dir_all(&opts.work_dir).map_err(|source| BenchError::WorkDir {
        path: opts.work_dir.clone(),
        source,
    })?;
    let robot = format!("bench-{}", std::process::id());
    // Loaded first: a bad --arm config fails before minutes of measuring.
    let (arm_configs, arms_skipped) = arms::arm_configs(&opts.arm_configs)?;
    let config = runs::bench_config(&robot, scale.speed_duration_s, PlantClock::Lockstep);
    let experiment = Experiment::new(&config)?;
    let period_ns = config.control_loop.period_ns;

    // 1. Lateness: halc's loop, then cyclictest, same interval / priority / CPU / samples.
    let cpu = opts.cpu.unwrap_or(machine.cpus.saturating_sub(1));
    let setup = LatenessSetup {
        interval_us: period_ns / 1_000,
        samples: scale.lateness_samples,
        priority: i32::from(config.rt.priority),
        cpu,
    };
    tracing::info!(?setup, "1/8 loop lateness: halc");
    let halc = lateness::run_halc_loop(&setup)?;
    let (cyclictest, cyclictest_tuned) = match lateness::find_cyclictest() {
        None => {
            let note = "cyclictest is not installed (Debian/Ubuntu: `apt-get install rt-tests`)";
            (Err(note.to_owned()), None)
        }
        Some(exe) => {
            tracing::info!("1/8 loop lateness: cyclictest");
            let plain = lateness::run_cyclictest(&exe, &setup, false);
            let tuned = scale.tuned_cyclictest.then(|| {
                tracing::info!("1/8 loop lateness: cyclictest with its system tuning");
                lateness::run_cyclictest(&exe, &setup, true)
            });
            (plain, tuned)
        }
    };
    let lateness = LatenessSection {
        interval_us: setup.interval_us,
        priority: setup.priority,
        cpu,
        halc,
        cyclictest,
        cyclictest_tuned,
    };

    // 2. Round trip: product harness, then bare ping-pong.
    tracing::info!(round_trips = scale.round_trips, "2/8 round trip: product");
    let product = roundtrip::product_round_trip(&experiment, scale.round_trips)?;
    tracing::info!("2/8 round trip: bare iceoryx2");
    let bare = roundtrip::bare_ping_pong(scale.round_trips)?;

    // 3. Compute.
    tracing::info!(cycles = scale.compute_cycles, "3/8 compute");
    let compute = compute::measure_compute(&experiment, scale.compute_cycles)?;

    // 4. Speed: in-process, then two-process lockstep with and without recording.
    tracing::info!(duration_s = scale.speed_duration_s, "4/8 speed: halc sim");
    let sim = runs::sim_speed(&config)?;
    let spec = |stem: &str, config, fast, record| LaunchSpec {
        halc: opts.halc_exe.clone(),
        dir: opts.work_dir.clone(),
        stem: stem.to_owned(),
        config,
        fast,
        record,
        rss_interval: None,
        live_clients: 0,
    };
    tracing::info!("4/8 speed: halc launch --fast");
    let fast_run = runs::launch_run(&spec("fast", config.clone(), true, true))?;
    let cross_process = runs::cross_process_cycle(&fast_run)?;
    tracing::info!("4/8 speed: halc launch --fast --no-record");
    let fast_bare = runs::launch_run(&spec("fast-norec", config.clone(), true, false))?;
    let fast_speed = |run: &LaunchRun| Speed {
        simulated_s: run.timing.cycles as f64 * period_ns as f64 / 1e9,
        wall_s: run.wall_s,
    };
    let speed = SpeedSection {
        sim,
        fast: fast_speed(&fast_run),
        fast_no_record: fast_speed(&fast_bare),
        fast_loop_only: cross_process.as_ref().map(|x| Speed {
            simulated_s: fast_run.timing.cycles as f64 * period_ns as f64 / 1e9,
            wall_s: x.loop_span_s,
        }),
        fast_drops: (fast_run.controller_drops, fast_run.plant_drops()?),
    };

    // 5. Real time: recording off, on, and on with the live view watched (realtime plant
    // clock: both processes periodic), in rounds of rotating order.
    let rt_config = runs::bench_config(&robot, scale.realtime_duration_s, PlantClock::Realtime);
    let mut rounds = Vec::with_capacity(scale.recording_rounds);
    for round in 0..scale.recording_rounds {
        let mut runs: [Option<RealtimeRun>; 3] = [None, None, None];
        for i in 0..3 {
            let variant = (round + i) % 3;
            let (name, record, clients) = match variant {
                0 => ("off", false, 0),
                1 => ("on", true, 0),
                _ => ("live", true, LIVE_CLIENTS),
            };
            tracing::info!(
                round,
                duration_s = scale.realtime_duration_s,
                "5/8 real time: recording {name}"
            );
            let mut s = spec(
                &format!("rt-{name}-{round}"),
                rt_config.clone(),
                false,
                record,
            );
            s.live_clients = clients;
            runs[variant] = Some(realtime_run(&runs::launch_run(&s)?)?);
        }
        let [off, on, live] = runs.map(|r| r.expect("each variant ran once"));
        rounds.push(RecordingRound { off, on, live });
    }
    let recording = RecordingSection {
        rounds,
        live_clients: LIVE_CLIENTS,
    };

    // 6. Soak.
    let soak = match opts.soak_minutes {
        None => None,
        Some(minutes) => {
            tracing::info!(minutes, "6/8 soak: resident memory of both processes");
            let duration_s = minutes * 60.0;
            let interval = Duration::from_secs_f64((duration_s / 600.0).max(1.0));
            let mut s = spec(
                "soak",
                runs::bench_config(&robot, duration_s, PlantClock::Realtime),
                false,
                true,
            );
            s.rss_interval = Some(interval);
            let run = runs::launch_run(&s)?;
            Some(SoakSection {
                minutes,
                run: realtime_run(&run)?,
                samples: run.rss,
            })
        }
    };

    // 7. Arm size.
    let arms = arms::measure_arms(
        &config,
        arm_configs,
        arms_skipped,
        scale.compute_cycles,
        scale.speed_duration_s,
        |stem, config| spec(stem, config, true, true),
    )?;

    // 8. Drives.
    tracing::info!(
        rounds = scale.drive_rounds,
        "8/8 drives: plant-sim vs the EtherCAT bridge"
    );
    let drives = drives::measure_drives(
        &opts.halc_exe,
        &opts.work_dir,
        &robot,
        scale.drive_duration_s,
        scale.drive_rounds,
    )?;

    if !opts.keep_runs {
        let _ = std::fs::remove_dir_all(&opts.work_dir);
    }
    Ok(BenchReport {
        machine,
        quick: opts.quick,
        scale,
        wall_s: started.elapsed().as_secs_f64(),
        lateness,
        round_trip: RoundTripSection {
            product,
            bare,
            cross_process,
        },
        compute,
        period_us: period_ns as f64 / 1e3,
        deadline_us: config.control_loop.deadline_us as f64,
        speed,
        recording,
        soak,
        arms,
        drives,
    })
}
