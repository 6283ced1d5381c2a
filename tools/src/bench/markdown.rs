//! `BENCHMARKS.md`: the machine, a summary of the ratios, one section per comparison, and what
//! limits the figures on the machine measured.

use std::fmt::Write as _;

use halc::rt::{Percentiles, RtObtained, SchedPolicy};

use super::dist::{Distribution, Ratios};
use super::lateness::CyclictestRun;
use super::runs::RssSample;
use super::{BenchReport, RealtimeRun};

/// The section headings every `BENCHMARKS.md` has, in order.
pub const SECTION_HEADINGS: [&str; 12] = [
    "## Machine",
    "## Summary",
    "## 1. Loop wake-up lateness: halc vs cyclictest",
    "## 2. State-to-torque round trip: product vs bare iceoryx2",
    "## 3. Controller compute time per cycle",
    "## 4. Simulated seconds per wall second",
    "## 5. Recording and live view: off, on, on + live",
    "## 6. Resident memory over a real-time run",
    "## 7. Arm size: 2, 6 and 7 joints",
    "## 8. Drives: plant-sim vs the EtherCAT bridge on emulated drives",
    "## What limits these figures on this machine",
    "## Reproducing",
];

fn us(v: f64) -> String {
    if v >= 100.0 {
        format!("{v:.0}")
    } else if v >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

fn ratio(r: Option<f64>) -> String {
    r.map_or_else(|| "n/a".into(), |r| format!("{r:.2}x"))
}

fn four(d: &Distribution) -> String {
    format!(
        "{} / {} / {} / {}",
        us(d.p50_us),
        us(d.p99_us),
        us(d.p999_us),
        us(d.max_us)
    )
}

fn four_p(p: &Percentiles) -> String {
    format!(
        "{} / {} / {} / {}",
        us(p.p50),
        us(p.p99),
        us(p.p999),
        us(p.max)
    )
}

fn ratios(r: &Ratios) -> String {
    format!(
        "{} / {} / {} / {}",
        ratio(r.p50),
        ratio(r.p99),
        ratio(r.p999),
        ratio(r.max)
    )
}

fn percentiles_ratio(a: &Percentiles, b: &Percentiles) -> Ratios {
    let r = |x: f64, y: f64| (y > 0.0).then(|| x / y);
    Ratios {
        p50: r(a.p50, b.p50),
        p99: r(a.p99, b.p99),
        p999: r(a.p999, b.p999),
        max: r(a.max, b.max),
    }
}

fn dist_row(out: &mut String, name: &str, d: &Distribution, extra: &str) {
    let _ = writeln!(
        out,
        "| {name} | {} | {} | {} | {} | {} | {} | {extra} |",
        d.n,
        us(d.p50_us),
        us(d.p99_us),
        us(d.p999_us),
        us(d.max_us),
        us(d.mean_us)
    );
}

const DIST_HEADER: &str = "| | samples | p50 [us] | p99 [us] | p99.9 [us] | max [us] | mean [us] | notes |\n|---|---:|---:|---:|---:|---:|---:|---|";

fn rt_text(rt: &RtObtained) -> String {
    let policy = match rt.policy {
        SchedPolicy::Fifo => format!("SCHED_FIFO {}", rt.priority),
        SchedPolicy::Other => "SCHED_OTHER".to_owned(),
    };
    format!(
        "{policy}, memory {}, {}, timer slack {} ns",
        if rt.locked { "locked" } else { "not locked" },
        rt.cpu
            .map_or_else(|| "not pinned".to_owned(), |c| format!("pinned to CPU {c}")),
        rt.timer_slack_ns
    )
}

fn limit_text(v: Option<u64>) -> String {
    v.map_or_else(|| "unlimited".into(), |v| v.to_string())
}

fn realtime_row(out: &mut String, name: &str, r: &RealtimeRun) {
    let t = &r.timing;
    let _ = writeln!(
        out,
        "| {name} | {} | {} | {} | {} | {} | {} | {} | {} | {:.1} |",
        t.cycles,
        t.skipped,
        t.deadline_misses,
        t.stale,
        four_p(&t.lateness_us),
        four_p(&t.compute_us),
        r.controller_drops,
        r.plant_drops
            .map_or_else(|| "not recorded".into(), |d| d.to_string()),
        r.wall_s
    );
}

/// Resident-memory figures of one process over a soak: (first sample after the first tenth of
/// the run, maximum, last) [KiB].
fn rss_figures(samples: &[RssSample], f: impl Fn(&RssSample) -> u64) -> Option<(u64, u64, u64)> {
    let last = samples.last()?;
    let settle = last.t_s * 0.1;
    let start = samples.iter().find(|s| s.t_s >= settle && f(s) > 0)?;
    let max = samples.iter().map(&f).max()?;
    Some((f(start), max, f(last)))
}

/// Writes the report as Markdown.
pub fn render_markdown(r: &BenchReport) -> String {
    let mut o = String::new();
    let m = &r.machine;
    let l = &r.lateness;
    let rt = &r.round_trip;
    let c = &r.compute;
    let s = &r.speed;
    let rec = &r.recording;

    let _ = writeln!(o, "# halc benchmarks\n");
    let _ = writeln!(
        o,
        "Written by `halc bench{}` on {} in {:.0} s of wall time{}. Every comparison below was \
         measured in this one run, the two sides right after each other, and is given as a ratio \
         (halc / reference): absolute times on this machine change from run to run with the load \
         of the host and of the other processes.\n",
        if r.quick { " --quick" } else { "" },
        m.date_utc,
        r.wall_s,
        if r.quick {
            " (quick mode: short runs, the figures are indicative only)"
        } else {
            ""
        }
    );

    // Machine.
    let _ = writeln!(o, "{}\n", SECTION_HEADINGS[0]);
    let _ = writeln!(o, "| | |\n|---|---|");
    let _ = writeln!(
        o,
        "| CPU | {}, {} online CPUs{} |",
        m.cpu_model,
        m.cpus,
        if m.virtual_machine {
            ", virtual machine (`hypervisor` CPU flag)"
        } else {
            ""
        }
    );
    let _ = writeln!(
        o,
        "| Kernel | {} `{}` |",
        m.kernel_release, m.kernel_version
    );
    let _ = writeln!(
        o,
        "| PREEMPT_RT | {} (preemption model: {}; `/sys/kernel/realtime` {}) |",
        if m.preempt_rt { "yes" } else { "no" },
        m.preemption_model(),
        if m.preempt_rt { "= 1" } else { "absent or 0" }
    );
    let _ = writeln!(
        o,
        "| Isolated CPUs | {} |",
        if m.isolated_cpus.is_empty() {
            "none"
        } else {
            &m.isolated_cpus
        }
    );
    let _ = writeln!(o, "| Clock source | {} |", m.clocksource);
    let _ = writeln!(
        o,
        "| Privileges | euid {}, RLIMIT_RTPRIO {}, RLIMIT_MEMLOCK {} |",
        m.euid,
        limit_text(m.rtprio_limit),
        limit_text(m.memlock_limit_bytes)
    );
    let _ = writeln!(
        o,
        "| RT settings obtained, benchmark loop | {} |",
        rt_text(&l.halc.rt)
    );
    let _ = writeln!(
        o,
        "| RT settings obtained, controller of `halc launch` | {} |",
        rec.rounds
            .first()
            .map_or_else(|| "not run".into(), |r| rt_text(&r.on.timing.rt))
    );
    let _ = writeln!(
        o,
        "| Memory | {} MiB; 1-minute load average at the start: {:.2} |",
        m.memory_mib, m.load_avg_1min
    );
    let _ = writeln!(o, "| Host | {} |", m.host);
    let _ = writeln!(o, "| Kernel command line | `{}` |\n", m.cmdline);

    // Summary.
    let ct = l.cyclictest.as_ref().ok();
    let _ = writeln!(o, "{}\n", SECTION_HEADINGS[1]);
    let _ = writeln!(
        o,
        "| Comparison | halc | reference | ratio halc / reference |\n|---|---|---|---|"
    );
    match ct {
        Some(ct) => {
            let _ = writeln!(
                o,
                "| 1. wake-up lateness p50 / p99 / p99.9 / max [us] | {} | cyclictest: {} | {} |",
                four(&l.halc.wake_vs_due),
                four(&ct.latency),
                ratios(&l.halc.wake_vs_due.ratio_to(&ct.latency))
            );
        }
        None => {
            let _ = writeln!(
                o,
                "| 1. wake-up lateness p50 / p99 / p99.9 / max [us] | {} | cyclictest: not run | n/a |",
                four(&l.halc.wake_vs_due)
            );
        }
    }
    let _ = writeln!(
        o,
        "| 2. state-to-torque round trip p50 / p99 / p99.9 / max [us] | {} | bare iceoryx2: {} | {} |",
        four(&rt.product.round_trip),
        four(&rt.bare),
        ratios(&rt.product.round_trip.ratio_to(&rt.bare))
    );
    let _ = writeln!(
        o,
        "| 3. `ControlCycle::step` p50 / p99 / p99.9 / max [us] | {} | deadline budget {} us | {:.2}% of the budget at p99 |",
        four(&c.cycle_step),
        us(r.deadline_us),
        100.0 * c.cycle_step.p99_us / r.deadline_us
    );
    let _ = writeln!(
        o,
        "| 4. simulated s per wall s, {} s experiment | `launch --fast`: {:.1}x real time (whole command){} | `sim` in-process: {:.1}x | {} |",
        s.sim.simulated_s,
        s.fast.factor(),
        s.fast_loop_only
            .map_or_else(String::new, |l| format!(", {:.1}x (loop only)", l.factor())),
        s.sim.factor(),
        ratio(Some(s.fast.factor() / s.sim.factor()))
    );
    let (off, on, live) = (
        rec.median_lateness(|r| &r.off),
        rec.median_lateness(|r| &r.on),
        rec.median_lateness(|r| &r.live),
    );
    let _ = writeln!(
        o,
        "| 5. lateness p50 / p99 / p99.9 / max [us], recording on vs off (median of {} rounds) | {} | {} | {} |",
        rec.rounds.len(),
        four_p(&on),
        four_p(&off),
        ratios(&percentiles_ratio(&on, &off))
    );
    let _ = writeln!(
        o,
        "| 5. lateness p50 / p99 / p99.9 / max [us], recording + live view ({} clients) vs off | {} | {} | {} |",
        rec.live_clients,
        four_p(&live),
        four_p(&off),
        ratios(&percentiles_ratio(&live, &off))
    );
    let recorded = || rec.rounds.iter().flat_map(|r| [&r.on, &r.live]);
    let controller_drops: u64 = recorded().map(|r| r.controller_drops).sum();
    let plant_drops: Option<u64> = recorded().map(|r| r.plant_drops).sum();
    let _ = writeln!(
        o,
        "| 5. record drops of the recording runs (controller / plant) | {} / {} | must be 0 | {} |",
        controller_drops,
        plant_drops.map_or_else(|| "?".into(), |d| d.to_string()),
        if controller_drops == 0 && plant_drops == Some(0) {
            "ok"
        } else {
            "DROPS"
        }
    );
    let (fast_c, fast_p) = s.fast_drops;
    let _ = writeln!(
        o,
        "| 4. record drops of the `--fast` run (controller / plant) | {fast_c} / {} | 0 | {} |",
        fast_p.map_or_else(|| "?".into(), |d| d.to_string()),
        if fast_c == 0 && fast_p == Some(0) {
            "ok"
        } else {
            "DROPS: the recorder cannot keep up at this speed (see section 4)"
        }
    );
    arm_summary(&mut o, r);
    drives_summary_row(&mut o, &r.drives);
    match &r.soak {
        Some(soak) => {
            let growth = |f: fn(&RssSample) -> u64| {
                rss_figures(&soak.samples, f).map_or_else(
                    || "n/a".into(),
                    |(a, _, z)| format!("{:+} KiB", z as i64 - a as i64),
                )
            };
            let _ = writeln!(
                o,
                "| 6. resident memory growth over {} min (controller / plant) | {} / {} | flat | see section 6 |\n",
                soak.minutes,
                growth(|s| s.controller_kib),
                growth(|s| s.plant_kib)
            );
        }
        None => {
            let _ = writeln!(
                o,
                "| 6. resident memory over a soak | not run | `--soak-minutes N` | |\n"
            );
        }
    }

    // 1.
    let _ = writeln!(o, "{}\n", SECTION_HEADINGS[2]);
    let _ = writeln!(
        o,
        "Both loops only wake up: {} wake-ups each at {} us, `SCHED_FIFO` priority {}, pinned to \
         CPU {}, memory locked, one after the other. The compared figure is cyclictest's latency: \
         wake time minus the time the wake-up was due. For halc that is `lateness + skipped_before \
         * period` (both skip the intervals a stall has passed and measure the stall once); \
         halc's own `lateness` (against the slot it runs, below one period by construction) is \
         shown too. cyclictest runs with `--default-system` so that both loops see the same \
         system; the tuned row lets cyclictest hold `/dev/cpu_dma_latency` at 0 while it runs.\n",
        r.scale.lateness_samples, l.interval_us, l.priority, l.cpu
    );
    let _ = writeln!(o, "{DIST_HEADER}");
    dist_row(
        &mut o,
        "halc `PeriodicLoop`, wake - due",
        &l.halc.wake_vs_due,
        &format!(
            "{} slots skipped, max stall {} us, {:.1} s",
            l.halc.skipped,
            us(l.halc.max_stall_us),
            l.halc.wall_s
        ),
    );
    dist_row(
        &mut o,
        "halc `PeriodicLoop`, `lateness`",
        &l.halc.lateness,
        "against the slot run",
    );
    let ct_row = |o: &mut String, name: &str, run: &Result<CyclictestRun, String>| match run {
        Ok(ct) => dist_row(
            o,
            name,
            &ct.latency,
            &format!("`{}`, {:.1} s", ct.command, ct.wall_s),
        ),
        Err(note) => {
            let _ = writeln!(o, "| {name} | | | | | | | not run: {note} |");
        }
    };
    ct_row(&mut o, "cyclictest `--default-system`", &l.cyclictest);
    if let Some(tuned) = &l.cyclictest_tuned {
        ct_row(&mut o, "cyclictest, tuned", tuned);
    }
    if let Some(ct) = ct {
        let _ = writeln!(
            o,
            "\nRatio halc / cyclictest (p50 / p99 / p99.9 / max): {}.",
            ratios(&l.halc.wake_vs_due.ratio_to(&ct.latency))
        );
    }
    let _ = writeln!(o);

    // 2.
    let _ = writeln!(o, "{}\n", SECTION_HEADINGS[3]);
    let _ = writeln!(
        o,
        "Two threads in one process, each with its own iceoryx2 node, normal priority, event \
         wake-ups on both sides; measured on the plant side from just before publishing to having \
         the answer, {} round trips after a warm-up. Product: `DriveEndpoint::publish_state` -> \
         `ControllerEndpoint::wait_for_state` -> `ControlCycle::step` on the paper experiment \
         (the arm advanced by the RK4 model between round trips, untimed) -> `publish_command` -> \
         `DriveEndpoint::wait_for_command`. Bare: the same `JointState` ({} bytes) and \
         `TorqueCommand` ({} bytes) over raw iceoryx2 publish-subscribe + event services with the \
         contract's settings; the answer is a fixed command.\n",
        r.scale.round_trips,
        std::mem::size_of::<halc::contract::JointState>(),
        std::mem::size_of::<halc::contract::TorqueCommand>()
    );
    let _ = writeln!(o, "{DIST_HEADER}");
    dist_row(&mut o, "product round trip", &rt.product.round_trip, "");
    dist_row(
        &mut o,
        "of which `ControlCycle::step`",
        &rt.product.step,
        "controller side",
    );
    dist_row(&mut o, "bare iceoryx2 ping-pong", &rt.bare, "");
    if let Some(x) = &rt.cross_process {
        dist_row(
            &mut o,
            "two processes, lockstep cycle",
            &x.lockstep_cycle,
            "from the `launch --fast` logs: plant stamp k -> k+1 (RK4, both hops, control, recording)",
        );
        dist_row(
            &mut o,
            "two processes, state -> command",
            &x.state_to_command,
            "controller publish time - plant state stamp",
        );
    }
    let _ = writeln!(
        o,
        "\nRatio product / bare (p50 / p99 / p99.9 / max): {}.\n",
        ratios(&rt.product.round_trip.ratio_to(&rt.bare))
    );

    // 3.
    let _ = writeln!(o, "{}\n", SECTION_HEADINGS[4]);
    let _ = writeln!(
        o,
        "A timing loop (`CLOCK_MONOTONIC` around each call, {} steps after a warm-up) on the paper \
         experiment's closed loop; the arm is integrated between steps, untimed.\n",
        r.scale.compute_cycles
    );
    let _ = writeln!(o, "{DIST_HEADER}");
    dist_row(
        &mut o,
        "`ControlCycle::step`",
        &c.cycle_step,
        "what the daemon runs per cycle",
    );
    dist_row(&mut o, "`HybridLaw::step`", &c.law_step, "the law alone");
    dist_row(
        &mut o,
        "plant `Rk4::step`",
        &c.plant_step,
        "one period of the simulated arm (plant-sim's work per cycle)",
    );
    let _ = writeln!(
        o,
        "\nAt p99 a cycle step uses {:.2}% of the {} us period and {:.2}% of the {} us deadline \
         budget.\n",
        100.0 * c.cycle_step.p99_us / r.period_us,
        us(r.period_us),
        100.0 * c.cycle_step.p99_us / r.deadline_us,
        us(r.deadline_us)
    );

    // 4.
    let _ = writeln!(o, "{}\n", SECTION_HEADINGS[5]);
    let _ = writeln!(
        o,
        "The paper experiment ({} s of trajectory time at 1 kHz). `launch --fast` is timed as the \
         whole command (process start, plant-sim start, handshake, run, log finalisation); the \
         issue's target for it is at least 30x real time on the 120 s experiment.\n",
        s.sim.simulated_s
    );
    let _ = writeln!(
        o,
        "| run | simulated [s] | wall [s] | simulated s per wall s |\n|---|---:|---:|---:|"
    );
    let mut speeds = vec![
        ("`halc sim` (in-process)", s.sim),
        (
            "`halc launch --fast` (two processes, recording), whole command",
            s.fast,
        ),
        (
            "`halc launch --fast --no-record`, whole command",
            s.fast_no_record,
        ),
    ];
    if let Some(loop_only) = s.fast_loop_only {
        speeds.push((
            "`halc launch --fast` (recording), controller loop only (first wake-up to last publish)",
            loop_only,
        ));
    }
    for (name, sp) in speeds {
        let _ = writeln!(
            o,
            "| {name} | {:.1} | {:.2} | {:.1}x |",
            sp.simulated_s,
            sp.wall_s,
            sp.factor()
        );
    }
    let target = if s.sim.simulated_s >= 120.0 {
        if s.fast.factor() >= 30.0 {
            "It meets the 30x target as a whole command."
        } else {
            "It misses the 30x target as a whole command."
        }
    } else {
        "The 30x target applies to the 120 s experiment of the full run."
    };
    let _ = writeln!(
        o,
        "\n`launch --fast` (whole command, recording) runs at {:.2}x the in-process speed. \
         {target}\n",
        s.fast.factor() / s.sim.factor()
    );
    let cycles = (s.fast.simulated_s * 1e6 / r.period_us).round();
    let _ = writeln!(
        o,
        "Record drops of the recording `--fast` run: controller {fast_c} of {cycles} cycles \
         ({:.1}%), plant {}.{}\n",
        100.0 * fast_c as f64 / cycles.max(1.0),
        fast_p.map_or_else(|| "?".into(), |d| d.to_string()),
        if fast_c > 0 || fast_p.is_some_and(|d| d > 0) {
            " In fast mode both processes ping-pong without sleeping at `SCHED_FIFO` priority, so \
             on this 2-CPU machine the recorders' writer threads (normal priority) get too little \
             CPU to drain their rings; the drops are counted and reported (`record_drops`), never \
             silent, but such a log is incomplete."
        } else {
            ""
        }
    );

    // 5.
    let _ = writeln!(o, "{}\n", SECTION_HEADINGS[6]);
    let _ = writeln!(
        o,
        "`halc launch` in real time ({} s each, plant-sim on its realtime clock, both processes \
         periodic at 1 kHz): with `--no-record`, recording both MCAP logs, and recording with the \
         live view on and {} WebSocket clients subscribed to every controller channel. {} rounds, \
         each running the three right after each other in an order that rotates from round to \
         round. Figures are the controller's `\"timing\"` summary.\n",
        r.scale.realtime_duration_s,
        rec.live_clients,
        rec.rounds.len()
    );
    let _ = writeln!(
        o,
        "| round | run | cycles | skipped | deadline misses | stale | lateness p50 / p99 / p99.9 / max [us] | compute p50 / p99 / p99.9 / max [us] | controller drops | plant drops | wall [s] |\n|---:|---|---:|---:|---:|---:|---|---|---:|---:|---:|"
    );
    for (i, round) in rec.rounds.iter().enumerate() {
        realtime_row(&mut o, &format!("{} | recording off", i + 1), &round.off);
        realtime_row(&mut o, &format!("{} | recording on", i + 1), &round.on);
        realtime_row(
            &mut o,
            &format!("{} | recording + live", i + 1),
            &round.live,
        );
    }
    let (off, on, live) = (
        rec.median_lateness(|r| &r.off),
        rec.median_lateness(|r| &r.on),
        rec.median_lateness(|r| &r.live),
    );
    let _ = writeln!(
        o,
        "\nMedian over the rounds, lateness p50 / p99 / p99.9 / max [us]: off {}, on {}, on + live {}.\n\n\
         Ratio to recording off (p50 / p99 / p99.9 / max): recording on {}; recording + live view {}.\n",
        four_p(&off),
        four_p(&on),
        four_p(&live),
        ratios(&percentiles_ratio(&on, &off)),
        ratios(&percentiles_ratio(&live, &off)),
    );
    let delivered: Vec<String> = rec
        .rounds
        .iter()
        .filter_map(|r| r.live.live.as_ref())
        .map(|l| {
            let per_client: Vec<String> =
                l.clients.iter().map(|c| c.messages.to_string()).collect();
            format!("{} (dropped {})", per_client.join(" / "), l.dropped)
        })
        .collect();
    let _ = writeln!(
        o,
        "Live-view messages received per client, by round: {}.\n",
        delivered.join("; ")
    );

    // 6.
    let _ = writeln!(o, "{}\n", SECTION_HEADINGS[7]);
    match &r.soak {
        None => {
            let _ = writeln!(
                o,
                "Not run in this benchmark (`halc bench --soak-minutes N` samples `VmRSS` of both \
                 processes over an N-minute real-time run).\n"
            );
        }
        Some(soak) => {
            let _ = writeln!(
                o,
                "`halc launch` in real time for {} min (recording on, realtime plant), `VmRSS` of \
                 the controller (`halc launch`) and of plant-sim from `/proc/<pid>/status`, {} \
                 samples. Growth is from the first sample after the first tenth of the run to the \
                 last.\n",
                soak.minutes,
                soak.samples.len()
            );
            let _ = writeln!(
                o,
                "| process | at 10% [KiB] | max [KiB] | end [KiB] | growth [KiB] |\n|---|---:|---:|---:|---:|"
            );
            for (name, f) in [
                (
                    "controller",
                    (|s: &RssSample| s.controller_kib) as fn(&RssSample) -> u64,
                ),
                ("plant-sim", |s: &RssSample| s.plant_kib),
            ] {
                match rss_figures(&soak.samples, f) {
                    Some((a, max, z)) => {
                        let _ = writeln!(
                            o,
                            "| {name} | {a} | {max} | {z} | {:+} |",
                            z as i64 - a as i64
                        );
                    }
                    None => {
                        let _ = writeln!(o, "| {name} | n/a | n/a | n/a | n/a |");
                    }
                }
            }
            let t = &soak.run.timing;
            let _ = writeln!(
                o,
                "\nThe soak run: {} cycles, {} skipped, {} deadline misses, {} stale, lateness \
                 p50 / p99 / p99.9 / max {} us, drops {} / {}.\n",
                t.cycles,
                t.skipped,
                t.deadline_misses,
                t.stale,
                four_p(&t.lateness_us),
                soak.run.controller_drops,
                soak.run
                    .plant_drops
                    .map_or_else(|| "?".into(), |d| d.to_string())
            );
        }
    }

    arm_section(&mut o, r);

    drives_section(&mut o, r);

    // Limits.
    let _ = writeln!(o, "{}\n", SECTION_HEADINGS[10]);
    let mut limits = Vec::new();
    limits.push(format!(
        "**{} CPUs, shared.** The controller, plant-sim, their recorder threads, the status \
         threads and everything else on the machine share them; there is no core to give the loop \
         alone.",
        m.cpus
    ));
    if m.virtual_machine {
        let ct_max = ct.map_or(0.0, |ct| ct.latency.max_us);
        limits.push(format!(
            "**A virtual machine.** The host schedules the virtual CPUs; when it takes one away (we \
             have measured 1-30 ms, more under a parallel build), every loop on it wakes late, \
             whatever its priority. That is what the maxima show: {} us for halc's loop and {} us \
             for cyclictest in this run. Tails therefore describe the host, not the loop; the \
             ratio to cyclictest is the meaningful figure.",
            us(l.halc.wake_vs_due.max_us),
            us(ct_max)
        ));
    }
    if !m.preempt_rt {
        limits.push(format!(
            "**No PREEMPT_RT.** The kernel is {} ({}); a `SCHED_FIFO` thread can still be held up \
             by non-preemptible kernel sections and interrupt handling.",
            m.kernel_release,
            m.preemption_model()
        ));
    }
    if m.isolated_cpus.is_empty() {
        limits.push(
            "**No isolated cores** (`isolcpus` / `nohz_full` not set): the loop's CPU also runs \
             other threads and timer ticks, so the spin tail (`loop.spin_tail_us`) is off."
                .to_owned(),
        );
    }
    limits.push(format!(
        "**Load.** The 1-minute load average was {:.2} when the benchmark started (other builds \
         and tests may run alongside); the round-trip and compute figures run at normal priority \
         and see that load directly.",
        m.load_avg_1min
    ));
    for item in limits {
        let _ = writeln!(o, "- {item}");
    }
    let _ = writeln!(
        o,
        "\nOn a PREEMPT_RT kernel on bare metal, with the loop's core isolated, the same \
         benchmark's reference (cyclictest) typically drops to tens of microseconds at the maximum; \
         the ratio column says how much of that halc's loop would keep.\n"
    );

    // Reproducing.
    let _ = writeln!(o, "{}\n", SECTION_HEADINGS[11]);
    let _ =
        writeln!(
        o,
        "```sh\napt-get install rt-tests   # cyclictest (optional; section 1 notes its absence)\n\
         cargo build --release --workspace --bins\n\
         ./target/release/halc bench --out BENCHMARKS.md            # about {} min\n\
         ./target/release/halc bench --quick --out /tmp/bench.md    # under a minute, indicative\n\
         ./target/release/halc bench --soak-minutes 10 --out BENCHMARKS.md\n```\n\n\
         Root (or `CAP_SYS_NICE` + an `rtprio` limit and `CAP_IPC_LOCK` / a `memlock` limit) is \
         needed for the `SCHED_FIFO` and locked-memory settings; without them the runs go on at \
         normal priority and the RT rows above say so.",
        if r.quick { 4 } else { ((r.wall_s / 60.0).ceil() as u64).max(1) }
    );
    o
}

fn arm_section(o: &mut String, r: &BenchReport) {
    let a = &r.arms;
    let _ = writeln!(o, "{}\n", SECTION_HEADINGS[8]);
    let _ = writeln!(
        o,
        "Each arm's own config (the paper experiment; the shipped URDF arms with their payload), \
         lockstep: the compute loop of section 3 ({} steps), the URDF kernels timed on {} states \
         of the desired trajectory, and `halc sim` of {} s of trajectory time. Pinocchio's \
         inverse dynamics of a 7-joint arm takes well under 1 us on a desktop CPU; the \
         regressor-to-inverse-dynamics ratio is the machine-independent figure.\n",
        r.scale.compute_cycles, r.scale.compute_cycles, r.scale.speed_duration_s
    );
    let _ = writeln!(
        o,
        "| arm | joints | parameters | `ControlCycle::step` p50 / p99 [us] | `HybridLaw::step` p50 / p99 [us] | plant `Rk4::step` p50 / p99 [us] | `halc sim` wall [s] |\n|---|---:|---:|---|---|---|---:|"
    );
    for row in &a.rows {
        let c = &row.compute;
        let _ = writeln!(
            o,
            "| {} | {} | {} | {} / {} | {} / {} | {} / {} | {:.2} ({:.0}x real time) |",
            row.config,
            row.dof,
            row.parameters,
            us(c.cycle_step.p50_us),
            us(c.cycle_step.p99_us),
            us(c.law_step.p50_us),
            us(c.law_step.p99_us),
            us(c.plant_step.p50_us),
            us(c.plant_step.p99_us),
            row.sim.wall_s,
            row.sim.factor()
        );
    }
    let _ = writeln!(
        o,
        "\n| arm | inverse dynamics (RNEA) p50 / p99 [us] | standard regressor (10 n columns) p50 / p99 [us] | base regressor p50 / p99 [us] | mass matrix (CRBA) p50 / p99 [us] | base regressor / RNEA at p50 |\n|---|---|---|---|---|---:|"
    );
    for row in &a.rows {
        if let Some(k) = &row.kernels {
            let pair = |d: &Distribution| format!("{} / {}", us(d.p50_us), us(d.p99_us));
            let _ = writeln!(
                o,
                "| {} ({} joints) | {} | {} | {} | {} | {} |",
                row.config,
                row.dof,
                pair(&k.inverse_dynamics),
                pair(&k.regressor_standard),
                pair(&k.regressor_base),
                pair(&k.mass_matrix),
                ratio(
                    (k.inverse_dynamics.p50_us > 0.0)
                        .then(|| k.regressor_base.p50_us / k.inverse_dynamics.p50_us)
                )
            );
        }
    }
    match &a.fast {
        Some(f) => {
            let _ = writeln!(
                o,
                "\n`halc launch --fast` of {} ({} joints, two processes, recording): {:.1} s of \
                 trajectory time in {:.2} s of wall time, {:.1}x real time (whole command); \
                 record drops controller / plant: {} / {}.",
                f.config,
                f.dof,
                f.speed.simulated_s,
                f.speed.wall_s,
                f.speed.factor(),
                f.drops.0,
                f.drops.1.map_or_else(|| "?".into(), |d| d.to_string())
            );
        }
        None => {
            let _ = writeln!(o, "\nNo URDF arm config was measured.");
        }
    }
    if !a.skipped.is_empty() {
        let _ = writeln!(
            o,
            "\nNot found (run `halc bench` from a checkout, or pass `--arm FILE`): {}.",
            a.skipped.join(", ")
        );
    }
    let _ = writeln!(o);
}

fn arm_summary(o: &mut String, r: &BenchReport) {
    let rows = &r.arms.rows;
    let (Some(paper), Some(largest)) = (rows.first(), rows.iter().max_by_key(|row| row.dof)) else {
        return;
    };
    let joints: Vec<String> = rows.iter().map(|row| row.dof.to_string()).collect();
    let p99: Vec<String> = rows
        .iter()
        .map(|row| us(row.compute.cycle_step.p99_us))
        .collect();
    let _ = writeln!(
        o,
        "| 7. `ControlCycle::step` p99 at {} joints [us] | {} | {} joints: {} | {} |",
        joints.join(" / "),
        p99.join(" / "),
        paper.dof,
        us(paper.compute.cycle_step.p99_us),
        ratio(
            (paper.compute.cycle_step.p99_us > 0.0)
                .then(|| largest.compute.cycle_step.p99_us / paper.compute.cycle_step.p99_us)
        )
    );
    let _ = writeln!(
        o,
        "| 7. `halc sim` of {} s at {} joints, wall [s] | {:.2} | {} joints: {:.2} | {} |",
        largest.sim.simulated_s,
        largest.dof,
        largest.sim.wall_s,
        paper.dof,
        paper.sim.wall_s,
        ratio((paper.sim.wall_s > 0.0).then(|| largest.sim.wall_s / paper.sim.wall_s))
    );
    if let Some(f) = &r.arms.fast {
        let _ = writeln!(
            o,
            "| 7. `launch --fast` of {} s at {} joints, whole command [s] | {:.2} ({:.1}x real time) | `halc sim` of it: {:.2} | {} |",
            f.speed.simulated_s,
            f.dof,
            f.speed.wall_s,
            f.speed.factor(),
            largest.sim.wall_s,
            ratio((largest.sim.wall_s > 0.0).then(|| f.speed.wall_s / largest.sim.wall_s))
        );
    }
}

/// Medians over the rounds of section 8: (plant-sim, bridge) of `f`.
fn drive_medians(
    rounds: &[super::drives::DriveRound],
    f: impl Fn(&super::drives::DriveFigures) -> f64,
) -> (f64, f64) {
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    (
        median(rounds.iter().map(|r| f(&r.plant_sim)).collect()),
        median(rounds.iter().map(|r| f(&r.bridge)).collect()),
    )
}

fn drives_summary_row(o: &mut String, d: &super::drives::DriveSection) {
    match &d.rounds {
        Ok(rounds) if !rounds.is_empty() => {
            let (ps, ec) = drive_medians(rounds, |f| f.cycle_us[0]);
            let (ps99, ec99) = drive_medians(rounds, |f| f.cycle_us[1]);
            let _ = writeln!(
                o,
                "| 8. drive cycle p50 / p99 [us] | EtherCAT bridge: {} / {} | plant-sim: {} / {} | {} / {} |",
                us(ec),
                us(ec99),
                us(ps),
                us(ps99),
                ratio((ps > 0.0).then(|| ec / ps)),
                ratio((ps99 > 0.0).then(|| ec99 / ps99)),
            );
            let (ps, ec) = drive_medians(rounds, |f| f.state_to_torque.p50_us);
            let (ps99, ec99) = drive_medians(rounds, |f| f.state_to_torque.p99_us);
            let _ = writeln!(
                o,
                "| 8. state stamp to the drive tick applying its torque p50 / p99 [us] | EtherCAT bridge: {} / {} | plant-sim: {} / {} | {} / {} |",
                us(ec),
                us(ec99),
                us(ps),
                us(ps99),
                ratio((ps > 0.0).then(|| ec / ps)),
                ratio((ps99 > 0.0).then(|| ec99 / ps99)),
            );
        }
        Ok(_) => {}
        Err(why) => {
            let _ = writeln!(
                o,
                "| 8. drives: plant-sim vs the EtherCAT bridge | skipped: {why} | | |"
            );
        }
    }
}

fn drives_section(o: &mut String, r: &BenchReport) {
    let d = &r.drives;
    let _ = writeln!(o, "{}\n", SECTION_HEADINGS[9]);
    let rounds = match &d.rounds {
        Ok(rounds) => rounds,
        Err(why) => {
            let _ = writeln!(o, "Skipped: {why}.\n");
            return;
        }
    };
    let _ = writeln!(
        o,
        "The same controller (`halc run`, {} s, the paper arm with `config/paper-ethercat.toml`'s \
         gains) against plant-sim on its realtime clock and against `halc-ethercat` with two \
         emulated CiA 402 drives (`ecat-emulator`, halc's arm behind them) on a veth pair in a \
         network namespace; rounds: {}, each running plant-sim then the bridge. Drive cycle: \
         the drive's tick from wake-up to the state published (its runner's compute time). State \
         to torque: from a state's stamp to the drive tick that applies the command answering it \
         (the bridge sends it in that tick's exchange). Exchange: the bridge's process-data round \
         trip over the veth pair to the emulator (not a real-time process).\n",
        d.duration_s,
        rounds.len()
    );
    let _ = writeln!(
        o,
        "| round | drive | periods | drive cycle p50 / p99 / max [us] | state to torque p50 / p99 / p99.9 / max [us] | exchange p50 / p99 / p99.9 / max [us] | lost exchanges |\n|---:|---|---:|---|---|---|---:|"
    );
    for (i, round) in rounds.iter().enumerate() {
        for (name, f) in [
            ("plant-sim", &round.plant_sim),
            ("EtherCAT bridge", &round.bridge),
        ] {
            let _ = writeln!(
                o,
                "| {} | {name} | {} | {} / {} / {} | {} | {} | {} |",
                i + 1,
                f.periods,
                us(f.cycle_us[0]),
                us(f.cycle_us[1]),
                us(f.cycle_us[2]),
                four(&f.state_to_torque),
                f.exchange.as_ref().map_or_else(|| "-".into(), four),
                if f.exchange.is_some() {
                    f.lost_exchanges.to_string()
                } else {
                    "-".into()
                },
            );
        }
    }
    let (ps, ec) = drive_medians(rounds, |f| f.cycle_us[0]);
    let (pl, el) = drive_medians(rounds, |f| f.state_to_torque.p50_us);
    let _ = writeln!(
        o,
        "\nMedian over the rounds: drive cycle p50 {} us (bridge) vs {} us (plant-sim), {}; state \
         to torque p50 {} us vs {} us, {}. The bridge's cycle is its exchange; plant-sim's is one \
         RK4 step. State to torque is one or two periods, by the phase between the controller's \
         slots and the drive's ticks, which each run pick at random: a state published after the \
         controller's slot has started waits for the next slot, and the bridge publishes its \
         state one exchange (~0.1 ms) after its wake-up where plant-sim takes microseconds, so \
         more of its phases fall there.\n",
        us(ec),
        us(ps),
        ratio((ps > 0.0).then(|| ec / ps)),
        us(el),
        us(pl),
        ratio((pl > 0.0).then(|| el / pl)),
    );
}
