//! ethercrab against the emulated ring.

use crate::maindevice;
use crate::support::{bring_up, can_run, cycle, enable_all, Emulator, Netns};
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
        let mut last = enable_all(&group, &md, torque_of).await;
        let start: Vec<i32> = last.iter().map(|s| s.position_counts).collect();
        for _ in 0..300 {
            let (wkc, now) = cycle(&group, &md, &last, |i, _| (0x0f, torque_of(i))).await;
            assert_eq!(wkc, 3 * subdevices);
            last = now;
        }
        for (i, s) in last.iter().enumerate() {
            assert!(s.operation_enabled(), "drive {i}: {s:?}");
            assert_eq!(s.torque_permille, torque_of(i), "drive {i} torque actual");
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
        let emulator = Emulator::start(&ns, 2);
        let md = maindevice!(&ns);
        discover_configure_and_drive(&ns, emulator, md, 2);
    }
}

#[test]
fn ethercrab_discovers_configures_and_drives_seven_emulated_drives() {
    if can_run("ethercrab_discovers_configures_and_drives_seven_emulated_drives") {
        let ns = Netns::create("seven");
        let emulator = Emulator::start(&ns, 7);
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
    let _emulator = Emulator::start(&ns, 1);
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
    let mut emulator = Emulator::start(&ns, 2);
    let md = maindevice!(&ns);
    futures_lite::future::block_on(async {
        let group = bring_up(&md, 2).await.expect("bring-up");
        let mut last = enable_all(&group, &md, torque_of).await;
        for _ in 0..20 {
            last = cycle(&group, &md, &last, |i, _| (0x0f, torque_of(i)))
                .await
                .1;
        }
        assert!(last.iter().all(|s| s.torque_permille != 0));
        // The MainDevice stops sending for three times the default 100 ms watchdog.
        std::thread::sleep(Duration::from_millis(300));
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
            assert_eq!(s.torque_permille, 0);
        }
    });
}

#[test]
fn a_triggered_fault_shows_in_the_statusword_and_a_fault_reset_clears_it() {
    if !can_run("a_triggered_fault_shows_in_the_statusword_and_a_fault_reset_clears_it") {
        return;
    }
    let ns = Netns::create("fault");
    let mut emulator = Emulator::start(&ns, 2);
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
        assert_eq!(last[1].torque_permille, 0);
        assert!(
            last[0].operation_enabled(),
            "the other drive runs on: {:?}",
            last[0]
        );
        assert_eq!(last[0].torque_permille, 100);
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
        assert_eq!(last[1].torque_permille, 100, "re-enabled");
    });
}

#[test]
fn a_bad_control_command_is_answered_with_an_error() {
    if !can_run("a_bad_control_command_is_answered_with_an_error") {
        return;
    }
    let ns = Netns::create("control");
    let mut emulator = Emulator::start(&ns, 1);
    let answer = emulator.command("fault 5");
    assert_eq!(answer, ["error no SubDevice at position 5"]);
    let answer = emulator.command("jump");
    assert!(answer[0].starts_with("error unknown command"), "{answer:?}");
}
