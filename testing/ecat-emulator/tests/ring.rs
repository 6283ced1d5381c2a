//! ethercrab against the emulated ring.

use crate::maindevice;
use crate::support::{
    bring_up, can_run, cycle, emulator_binary, enable_all, towards_enabled, Emulator, Inputs,
    Netns, PowerStates,
};
use std::time::Duration;

fn torque_of(i: usize) -> i16 {
    // Even drives forwards, odd drives backwards.
    if i % 2 == 0 {
        200
    } else {
        -200
    }
}

fn discover_configure_and_drive(
    _ns: &Netns,
    mut emulator: Emulator,
    md: ethercrab::MainDevice<'static>,
    subdevices: u16,
) {
    futures_lite::future::block_on(async {
        let group = bring_up(&md, usize::from(subdevices))
            .await
            .expect("bring-up");
        // SDO in OP: a normal (not expedited) upload of the 14-byte device name, and an abort.
        let sd = group.subdevice(&md, 0).expect("drive 0");
        let name: [u8; 14] = sd.sdo_read(0x1008, 0).await.expect("0x1008");
        assert_eq!(&name, halc_ecat_emulator::sii::ORDER_STRING.as_bytes());
        match sd.sdo_read::<u32>(0x7000, 0).await {
            Err(ethercrab::error::Error::Mailbox(ethercrab::error::MailboxError::Aborted {
                code,
                address: 0x7000,
                ..
            })) => assert_eq!(u32::from(code), 0x0602_0000),
            other => panic!("expected an SDO abort, got {other:?}"),
        }
        let mut last = enable_all(&group, &md, torque_of).await;
        let start: Vec<i32> = last.iter().map(|s| s.position_counts).collect();
        let mut round_trips = Vec::with_capacity(300);
        for _ in 0..300 {
            let (wkc, now) = cycle(&group, &md, &last, |i, _| (0x0f, torque_of(i))).await;
            round_trips.push(crate::support::LAST_ROUND_TRIP.with(|c| c.get()));
            assert_eq!(wkc, 3 * subdevices);
            last = now;
        }
        round_trips.sort();
        eprintln!(
            "{subdevices} SubDevices: process data round trip (ethercrab tx_rx over veth) median {:?}, p99 {:?}, max {:?}",
            round_trips[150],
            round_trips[297],
            round_trips[299]
        );
        for (i, s) in last.iter().enumerate() {
            assert!(s.operation_enabled(), "drive {i}: {s:?}");
            assert_eq!(s.torque_actual, torque_of(i), "drive {i} torque actual");
            let moved = s.position_counts - start[i];
            if torque_of(i) > 0 {
                assert!(
                    moved > 0 && s.velocity_counts_s > 0,
                    "drive {i} moved {moved}"
                );
            } else {
                assert!(
                    moved < 0 && s.velocity_counts_s < 0,
                    "drive {i} moved {moved}"
                );
            }
        }
    });
    for (i, s) in emulator.status().iter().enumerate() {
        assert_eq!(s["al_status"], "0x0008", "drive {i} in OP");
    }
}

#[test]
fn ethercrab_discovers_configures_and_drives_two_emulated_drives() {
    if can_run("ethercrab_discovers_configures_and_drives_two_emulated_drives") {
        let ns = Netns::create("two");
        let emulator = Emulator::start(emulator_binary(), &ns, 2);
        let md = maindevice!(&ns);
        discover_configure_and_drive(&ns, emulator, md, 2);
    }
}

#[test]
fn ethercrab_discovers_configures_and_drives_seven_emulated_drives() {
    if can_run("ethercrab_discovers_configures_and_drives_seven_emulated_drives") {
        let ns = Netns::create("seven");
        let emulator = Emulator::start(emulator_binary(), &ns, 7);
        let md = maindevice!(&ns);
        discover_configure_and_drive(&ns, emulator, md, 7);
    }
}

#[test]
fn a_missing_subdevice_is_seen_at_its_position() {
    if !can_run("a_missing_subdevice_is_seen_at_its_position") {
        return;
    }
    let ns = Netns::create("missing");
    let _emulator = Emulator::start(emulator_binary(), &ns, 1);
    let md = maindevice!(&ns);
    let error = futures_lite::future::block_on(bring_up(&md, 2))
        .err()
        .expect("bring-up must fail");
    assert_eq!(error, "SubDevice missing at position 1: found 1 of 2");
}

#[test]
fn the_process_data_watchdog_turns_torque_off_when_the_maindevice_stops() {
    if !can_run("the_process_data_watchdog_turns_torque_off_when_the_maindevice_stops") {
        return;
    }
    let ns = Netns::create("watchdog");
    let mut emulator = Emulator::start(emulator_binary(), &ns, 2);
    let md = maindevice!(&ns);
    futures_lite::future::block_on(async {
        let group = bring_up(&md, 2).await.expect("bring-up");
        let mut last = enable_all(&group, &md, torque_of).await;
        for _ in 0..20 {
            last = cycle(&group, &md, &last, |i, _| (0x0f, torque_of(i)))
                .await
                .1;
        }
        assert!(last.iter().all(|s| s.torque_actual != 0));
        // The MainDevice sets a 30 ms process data watchdog (300 x 100 us), as the bridge will,
        // then stops sending for 60 ms: the 100 ms default would not have expired yet.
        for sd in group.iter(&md) {
            sd.register_write(0x0420u16, 300u16)
                .await
                .expect("watchdog time");
        }
        last = cycle(&group, &md, &last, |i, _| (0x0f, torque_of(i)))
            .await
            .1;
        assert!(last.iter().all(|s| s.operation_enabled()));
        std::thread::sleep(Duration::from_millis(60));
        for (i, s) in emulator.status().iter().enumerate() {
            assert_eq!(s["torque_permille"], "0", "drive {i}");
            assert_eq!(s["al_status"], "0x0014", "drive {i}: SAFE-OP with error");
            assert_eq!(s["al_code"], "0x001b", "drive {i}: sync manager watchdog");
            assert_eq!(s["watchdog_expirations"], "1", "drive {i}");
        }
        for sd in group.iter(&md) {
            let al: u16 = sd.register_read(0x0130u16).await.expect("AL status");
            assert_eq!(al, 0x0014);
        }
        // Inputs keep coming in SAFE-OP: the drives report the fault and no torque.
        let (_, now) = cycle(&group, &md, &last, |i, _| (0x0f, torque_of(i))).await;
        for s in &now {
            assert!(s.fault(), "{s:?}");
            assert_eq!(s.error_code, 0x8130);
            assert_eq!(s.torque_actual, 0);
        }
    });
}

#[test]
fn a_triggered_fault_shows_in_the_statusword_and_a_fault_reset_clears_it() {
    if !can_run("a_triggered_fault_shows_in_the_statusword_and_a_fault_reset_clears_it") {
        return;
    }
    let ns = Netns::create("fault");
    let mut emulator = Emulator::start(emulator_binary(), &ns, 2);
    let md = maindevice!(&ns);
    futures_lite::future::block_on(async {
        let group = bring_up(&md, 2).await.expect("bring-up");
        let mut last = enable_all(&group, &md, |_| 100).await;
        assert_eq!(emulator.command("fault 1 0x2310"), ["ok"]);
        let mut seen = false;
        for _ in 0..50 {
            last = cycle(&group, &md, &last, |_, _| (0x0f, 100)).await.1;
            if last[1].fault() {
                seen = true;
                break;
            }
        }
        assert!(seen, "fault not seen: {last:?}");
        assert_eq!(last[1].error_code, 0x2310);
        assert_eq!(last[1].torque_actual, 0);
        assert!(
            last[0].operation_enabled(),
            "the other drive runs on: {:?}",
            last[0]
        );
        assert_eq!(last[0].torque_actual, 100);
        // Enable operation does not clear a fault; the rising edge of bit 7 does.
        last = cycle(&group, &md, &last, |_, _| (0x0f, 100)).await.1;
        assert!(last[1].fault());
        // The inputs of an exchange are read before its outputs are taken: the answer to the
        // reset shows one exchange later (bit 7 held: no second edge).
        for _ in 0..2 {
            last = cycle(&group, &md, &last, |i, _| {
                (if i == 1 { 0x80 } else { 0x0f }, 100)
            })
            .await
            .1;
        }
        assert_eq!(
            last[1].statusword & 0x4f,
            0x40,
            "switch on disabled after the reset"
        );
        assert_eq!(last[1].error_code, 0);
        let last = enable_all(&group, &md, |_| 100).await;
        assert_eq!(last[1].torque_actual, 100, "re-enabled");
    });
}

#[test]
fn a_bad_control_command_is_answered_with_an_error() {
    if !can_run("a_bad_control_command_is_answered_with_an_error") {
        return;
    }
    let ns = Netns::create("control");
    let mut emulator = Emulator::start(emulator_binary(), &ns, 1);
    let answer = emulator.command("fault 5");
    assert_eq!(answer, ["error no SubDevice at position 5"]);
    let answer = emulator.command("jump");
    assert!(answer[0].starts_with("error unknown command"), "{answer:?}");
    assert_eq!(emulator.command("quit"), ["ok"]);
    assert!(emulator.wait().success(), "exit code 0 after quit");
}

#[test]
fn the_emulator_refuses_bad_arguments_and_a_missing_interface() {
    // No root needed: every case fails before a socket is opened.
    let bin = env!("CARGO_BIN_EXE_ecat-emulator");
    let run = |args: &[&str]| {
        std::process::Command::new(bin)
            .args(args)
            .env("RUST_LOG", "off")
            .output()
            .expect("run the emulator")
    };
    let out = run(&["--interface", "ecs0", "--subdevices", "x"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad value \"x\" for --subdevices"));
    assert_eq!(
        run(&["--subdevices", "2"]).status.code(),
        Some(2),
        "no interface"
    );
    assert_eq!(run(&["--frobnicate"]).status.code(), Some(2));
    let out = run(&["--interface", "no-such-if0"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("no network interface named \"no-such-if0\"")
    );
    let out = run(&["--interface", "lo", "--subdevices", "0"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least one SubDevice"));
    let out = run(&["--interface", "lo", "--config", "/no/such/halc.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/no/such/halc.toml"));
    let out = run(&["--interface", "lo", "--config", PAPER, "--subdevices", "3"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("more than the config's 2 joints"),
        "{out:?}"
    );
}

const PAPER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/paper.toml");

#[test]
fn with_a_halc_config_the_drives_move_halc_s_arm_braked_until_every_drive_is_enabled() {
    if !can_run("with_a_halc_config_the_drives_move_halc_s_arm_braked_until_every_drive_is_enabled")
    {
        return;
    }
    // The paper's arm starting off its resting position, so that gravity would move it.
    let text = std::fs::read_to_string(PAPER).expect("config/paper.toml");
    assert!(text.contains("q0_rad = [0.0, 0.0]"));
    let path = std::env::temp_dir().join(format!("ecat-emulator-{}.toml", std::process::id()));
    std::fs::write(
        &path,
        text.replace("q0_rad = [0.0, 0.0]", "q0_rad = [0.3, 0.2]"),
    )
    .unwrap();
    let ns = Netns::create("halcarm");
    let emulator = Emulator::start_with(
        emulator_binary(),
        &ns,
        &["--config", path.to_str().unwrap()],
    );
    let _ = std::fs::remove_file(&path);
    let md = maindevice!(&ns);
    let counts = |q: f64| (q / std::f64::consts::TAU * 131072.0).floor() as i32;
    futures_lite::future::block_on(async {
        let group = bring_up(&md, 2)
            .await
            .expect("bring-up: 2 drives from the config's dof");
        // Only drive 0 enabled: the whole arm stays braked at q0.
        let mut last = vec![Inputs::default(); 2];
        for _ in 0..60 {
            last = cycle(&group, &md, &last, |i, s| {
                (
                    if i == 0 {
                        towards_enabled(s.statusword)
                    } else {
                        0
                    },
                    0,
                )
            })
            .await
            .1;
        }
        assert!(last[0].operation_enabled() && !last[1].operation_enabled());
        assert_eq!(
            [last[0].position_counts, last[1].position_counts],
            [counts(0.3), counts(0.2)]
        );
        assert_eq!(
            [last[0].velocity_counts_s, last[1].velocity_counts_s],
            [0, 0]
        );
        // Both enabled with zero torque: the brake is off and the arm falls.
        let mut last = enable_all(&group, &md, |_| 0).await;
        for _ in 0..200 {
            last = cycle(&group, &md, &last, |_, _| (0x0f, 0)).await.1;
        }
        assert!(last[0].position_counts < counts(0.3) - 100, "{last:?}");
    });
    drop(emulator);
}

#[test]
fn a_malformed_frame_is_counted_and_the_emulator_answers_on() {
    if !can_run("a_malformed_frame_is_counted_and_the_emulator_answers_on") {
        return;
    }
    let ns = Netns::create("malformed");
    let mut emulator = Emulator::start(emulator_binary(), &ns, 1);
    // An EtherCAT frame whose datagram claims 200 bytes in a 14-byte payload.
    let mut frame = vec![0xff; 6];
    frame.extend_from_slice(&[0x10; 6]);
    frame.extend_from_slice(&[
        0x88, 0xa4, 14, 0x10, 7, 0, 0, 0, 0, 0, 200, 0, 0, 0, 0, 0, 0, 0,
    ]);
    frame.resize(60, 0);
    send_raw(&ns, frame);
    let mut answer = Vec::new();
    for _ in 0..100 {
        answer = emulator.command("status");
        if answer.last().is_some_and(|l| l.contains("malformed=1")) {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        answer.last().unwrap().contains("frames=0 malformed=1"),
        "{answer:?}"
    );
    // A good frame afterwards is answered.
    let md = maindevice!(&ns);
    let group =
        futures_lite::future::block_on(md.init_single_group::<8, 64>(ethercrab::std::ethercat_now))
            .expect("init");
    assert_eq!(group.len(), 1);
}

#[test]
fn a_link_down_leaves_the_emulator_running_its_watchdog_stops_torque_and_the_ring_recovers() {
    if !can_run(
        "a_link_down_leaves_the_emulator_running_its_watchdog_stops_torque_and_the_ring_recovers",
    ) {
        return;
    }
    let ns = Netns::create("linkdown");
    let mut emulator = Emulator::start(emulator_binary(), &ns, 2);
    let md = maindevice!(&ns);
    futures_lite::future::block_on(async {
        let group = bring_up(&md, 2).await.expect("bring-up");
        let mut last = enable_all(&group, &md, torque_of).await;
        for sd in group.iter(&md) {
            sd.register_write(0x0420u16, 1000u16)
                .await
                .expect("100 ms watchdog");
        }
        set_link(&ns, "down");
        std::thread::sleep(Duration::from_millis(300));
        for (i, s) in emulator.status().iter().enumerate() {
            assert_eq!(s["torque_permille"], "0", "drive {i}");
            assert_eq!(s["al_status"], "0x0014", "drive {i}");
        }
        set_link(&ns, "up");
        crate::support::wait_until_up(&ns);
        // Acknowledge the AL error and ask for OP again, reset the drive faults, enable.
        for sd in group.iter(&md) {
            sd.register_write(0x0120u16, 0x0018u16)
                .await
                .expect("AL control");
        }
        for sd in group.iter(&md) {
            let al: u16 = sd.register_read(0x0130u16).await.expect("AL status");
            assert_eq!(al, 0x0008);
        }
        for _ in 0..2 {
            last = cycle(&group, &md, &last, |_, _| (0x80, 0)).await.1;
        }
        assert!(last.iter().all(|s| s.statusword & 0x4f == 0x40), "{last:?}");
        let last = enable_all(&group, &md, torque_of).await;
        assert!(last.iter().all(|s| s.error_code == 0));
    });
}

fn set_link(ns: &Netns, state: &str) {
    let out = std::process::Command::new("ip")
        .args(["-n", &ns.name, "link", "set", crate::support::SUB_IF, state])
        .output()
        .expect("ip link set");
    assert!(out.status.success());
}

/// Sends one raw frame on the MainDevice end.
fn send_raw(ns: &Netns, frame: Vec<u8>) {
    let name = ns.name.clone();
    std::thread::spawn(move || {
        crate::support::enter_namespace(&name);
        let socket =
            halc_ecat_emulator::socket::RawSocket::open(crate::support::MAIN_IF).expect("socket");
        socket.send(&frame).expect("send");
    })
    .join()
    .expect("sender thread");
}

#[test]
fn a_cut_cable_drops_the_working_counter_and_the_ring_recovers_after_reconnect() {
    if !can_run("a_cut_cable_drops_the_working_counter_and_the_ring_recovers_after_reconnect") {
        return;
    }
    let ns = Netns::create("cut");
    let mut emulator = Emulator::start(emulator_binary(), &ns, 3);
    let md = maindevice!(&ns);
    futures_lite::future::block_on(async {
        let group = bring_up(&md, 3).await.expect("bring-up");
        let mut last = enable_all(&group, &md, torque_of).await;
        let drive2 = group.subdevice(&md, 2).expect("drive 2");
        drive2
            .register_write(0x0420u16, 500u16)
            .await
            .expect("50 ms watchdog");
        assert_eq!(emulator.command("cut 2"), ["ok"]);
        let (wkc, _) = cycle(&group, &md, &last, |i, _| (0x0f, torque_of(i))).await;
        assert_eq!(wkc, 6, "drive 2 no longer counts");
        // Drives 0 and 1 keep their process data; drive 2 sees none and its watchdog expires.
        for _ in 0..150 {
            let (wkc, now) = cycle(&group, &md, &last, |i, _| (0x0f, torque_of(i))).await;
            assert_eq!(wkc, 6);
            last = now;
        }
        let status = emulator.status();
        assert_eq!(status[0]["al_status"], "0x0008");
        assert_eq!(status[1]["al_status"], "0x0008");
        assert_eq!(status[2]["al_status"], "0x0014");
        assert_eq!(status[2]["torque_permille"], "0");
        assert_eq!(emulator.command("reconnect"), ["ok"]);
        let (wkc, _) = cycle(&group, &md, &last, |i, _| (0x0f, torque_of(i))).await;
        assert_eq!(wkc, 9, "drive 2 back (SAFE-OP still takes outputs)");
        let sd = group.subdevice(&md, 2).expect("drive 2");
        sd.register_write(0x0120u16, 0x0018u16)
            .await
            .expect("acknowledge, OP");
        let al: u16 = sd.register_read(0x0130u16).await.expect("AL status");
        assert_eq!(al, 0x0008);
    });
}

#[test]
fn ethercrab_runs_the_drives_dc_synchronous_on_sync0() {
    use ethercrab::subdevice_group::DcConfiguration;
    use ethercrab::DcSync;
    if !can_run("ethercrab_runs_the_drives_dc_synchronous_on_sync0") {
        return;
    }
    let ns = Netns::create("dc");
    let mut emulator = Emulator::start(emulator_binary(), &ns, 2);
    let md = maindevice!(&ns);
    futures_lite::future::block_on(async {
        let mut group = md
            .init_single_group::<8, 256>(ethercrab::std::ethercat_now)
            .await
            .expect("init");
        for (i, mut sd) in group.iter_mut(&md).enumerate() {
            crate::support::configure_drive(&sd, i)
                .await
                .expect("configure");
            sd.sdo_write(0x1c32, 1, 2u16)
                .await
                .expect("sync mode DC SYNC0");
            sd.sdo_write(0x1c32, 2, 1_000_000u32)
                .await
                .expect("cycle time");
            sd.set_dc_sync(DcSync::Sync0);
        }
        let group = group.into_pre_op_pdi(&md).await.expect("PRE-OP with PDI");
        let group = group
            .configure_dc_sync(
                &md,
                DcConfiguration {
                    start_delay: Duration::from_millis(50),
                    sync0_period: Duration::from_millis(1),
                    sync0_shift: Duration::ZERO,
                },
            )
            .await
            .expect("configure SYNC0");
        let group = group.into_safe_op(&md).await.expect("SAFE-OP");
        let group = group.into_op(&md).await.expect("OP");
        let mut last = vec![crate::support::Inputs::default(); 2];
        let mut start = None;
        for n in 0..400 {
            for (i, sd) in group.iter(&md).enumerate() {
                let cw = crate::support::towards_enabled(last[i].statusword);
                let mut o = sd.outputs_raw_mut();
                o[0..2].copy_from_slice(&cw.to_le_bytes());
                o[2..4].copy_from_slice(&torque_of(i).to_le_bytes());
                o[4] = 10;
            }
            let response = group.tx_rx_dc(&md).await.expect("tx/rx with DC");
            assert_eq!(response.working_counter, 6);
            last = group
                .iter(&md)
                .map(|sd| crate::support::Inputs::decode(&sd.inputs_raw()))
                .collect();
            if start.is_none() && last.iter().all(|s| s.operation_enabled()) {
                start = Some((n, last.clone()));
            }
            std::thread::sleep(response.extra.next_cycle_wait);
        }
        let (enabled_at, first) = start.expect("drives enabled");
        assert!(enabled_at < 100, "enabled after {enabled_at} cycles");
        for (i, s) in last.iter().enumerate() {
            assert_eq!(s.torque_actual, torque_of(i));
            let moved = s.position_counts - first[i].position_counts;
            assert_eq!(
                moved.signum(),
                i32::from(torque_of(i).signum()),
                "drive {i} moved {moved}"
            );
        }
        for sd in group.iter(&md) {
            let diff: u32 = sd.register_read(0x092cu16).await.expect("DC difference");
            assert!(diff & 0x7fff_ffff < 1_000, "DC difference {diff:#x}");
        }
    });
    for (i, s) in emulator.status().iter().enumerate() {
        let pulses: u64 = s["sync0_events"].parse().unwrap();
        // 400 cycles of 1 ms plus the exchanges: well over 300 pulses.
        assert!(pulses > 300, "drive {i}: {pulses} SYNC0 pulses");
        eprintln!(
            "drive {i}: {pulses} SYNC0 pulses handled, late by {} ns mean, {} ns max",
            s["sync0_late_mean_ns"], s["sync0_late_max_ns"]
        );
    }
}

#[test]
fn the_emulator_runs_as_a_library_in_a_thread_of_the_test() {
    use halc_ecat_emulator::control::ControlCommand;
    use halc_ecat_emulator::emulator::{self, ControlRequest, ControlSource, EmulatorConfig};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{mpsc, Arc};
    if !can_run("the_emulator_runs_as_a_library_in_a_thread_of_the_test") {
        return;
    }
    let ns = Netns::create("library");
    let (tx, rx) = mpsc::channel();
    let stop = Arc::new(AtomicBool::new(false));
    let name = ns.name.clone();
    let stop_thread = stop.clone();
    let thread = std::thread::spawn(move || {
        crate::support::enter_namespace(&name);
        let config = EmulatorConfig {
            interface: crate::support::SUB_IF.to_string(),
            subdevices: 2,
            ..EmulatorConfig::default()
        };
        emulator::run(&config, &stop_thread, ControlSource::Channel(rx))
    });
    let ask = |command: ControlCommand| {
        let (reply, answer) = mpsc::channel();
        tx.send(ControlRequest { command, reply })
            .expect("emulator thread alive");
        answer.recv_timeout(Duration::from_secs(5)).expect("answer")
    };
    // The first answer also means the socket is open.
    let status = ask(ControlCommand::Status);
    assert_eq!(status.len(), 3, "{status:?}");
    let md = maindevice!(&ns);
    futures_lite::future::block_on(async {
        let group = bring_up(&md, 2).await.expect("bring-up");
        let mut last = enable_all(&group, &md, |_| 100).await;
        assert_eq!(
            ask(ControlCommand::Fault {
                position: 0,
                code: 0x7500
            }),
            ["ok"]
        );
        for _ in 0..20 {
            last = cycle(&group, &md, &last, |_, _| (0x0f, 100)).await.1;
        }
        assert!(last[0].fault());
        assert_eq!(last[0].error_code, 0x7500);
        assert!(last[1].operation_enabled());
    });
    stop.store(true, Ordering::Relaxed);
    let counters = thread
        .join()
        .expect("emulator thread")
        .expect("emulator run");
    assert!(counters.frames > 100);
    assert_eq!(counters.malformed, 0);
}
