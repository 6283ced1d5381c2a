//! Another local user opens the command service (issue 7, row 10): with iceoryx2 0.10's
//! defaults the shared memory and service files are private to the user that created them, so a
//! second (non-root) user cannot open the robot's services at all: its `halc run` fails with a
//! clear error and the plant never sees a command. Needs root (to create the user and to run a
//! process as it); otherwise the test prints why it did not run and passes.

use std::os::unix::fs::{MetadataExt as _, PermissionsExt as _};
use std::path::Path;
use std::process::Command;

use crate::faults_support::*;

const TEST_USER: &str = "halc-fault-test";

/// Creates the unprivileged test user if needed; `None` (with the reason) if impossible.
fn test_user() -> Result<u32, String> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return Err("not root: cannot create a second user".into());
    }
    let id = |name: &str| {
        Command::new("id")
            .args(["-u", name])
            .output()
            .ok()
            .filter(|o| o.status.success())
            .and_then(|o| String::from_utf8_lossy(&o.stdout).trim().parse().ok())
    };
    if let Some(uid) = id(TEST_USER) {
        return Ok(uid);
    }
    let created = Command::new("useradd")
        .args([
            "--system",
            "--no-create-home",
            "--shell",
            "/usr/sbin/nologin",
        ])
        .arg(TEST_USER)
        .status()
        .map_err(|e| format!("useradd unavailable: {e}"))?;
    if !created.success() {
        return Err(format!("useradd {TEST_USER} failed: {created}"));
    }
    id(TEST_USER).ok_or_else(|| format!("{TEST_USER} has no uid after useradd"))
}

/// Mode bits of a file (its `meta`) that give access to the group or others.
fn shared_bits(meta: &std::fs::Metadata) -> u32 {
    meta.permissions().mode() & 0o077
}

#[test]
fn another_local_user_cannot_open_the_robots_services_and_the_plant_sees_no_command() {
    let uid = match test_user() {
        Ok(uid) => uid,
        Err(why) => {
            println!("skipped: {why}");
            return;
        }
    };
    let dir = tempfile::tempdir().unwrap();
    // The other user must be able to read the config and run the binary.
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    let robot = unique_robot("perm");
    let config = robust_config(&robot);
    let cfg = write(dir.path(), "cfg", &config);
    std::fs::set_permissions(&cfg, std::fs::Permissions::from_mode(0o644)).unwrap();
    // The build's halc, reachable for the other user wherever the checkout is (a clone in a
    // `mktemp -d` directory is closed to others): a hard link (or a copy) in `dir`.
    let exe = dir.path().join("halc");
    std::fs::hard_link(halc_exe(), &exe)
        .or_else(|_| std::fs::copy(halc_exe(), &exe).map(drop))
        .unwrap();
    let mut plant = spawn_plant(dir.path(), &cfg, "pp", &[]);
    wait_until("the plant's services exist", SOON, || {
        plant.stderr().contains("plant-sim serving")
    });

    // What iceoryx2 created for us: private to this user.
    let root = Path::new("/tmp/iceoryx2");
    assert_eq!(
        std::fs::metadata(root).unwrap().permissions().mode() & 0o007,
        0,
        "/tmp/iceoryx2 is closed to others"
    );
    let mut checked = 0;
    for entry in std::fs::read_dir("/dev/shm").unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        // The other tests of the harness process create and remove services meanwhile: a file
        // gone since the listing is not there to check.
        let meta = match std::fs::metadata(&path) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            meta => meta.unwrap(),
        };
        if !name.starts_with("iox2_") || meta.uid() != 0 {
            continue;
        }
        if name.ends_with(".global_mgmt") {
            // A node counter only (0666 in iceoryx2 0.10): no service data.
            continue;
        }
        assert_eq!(shared_bits(&meta), 0, "{} is shared", path.display());
        checked += 1;
    }
    assert!(
        checked > 0,
        "found the iceoryx2 shared memory files in /dev/shm"
    );

    let out = Command::new("runuser")
        .args(["-u", TEST_USER, "--"])
        .arg(&exe)
        .args(["run", "--fast", "--no-record", "--drive-timeout", "3"])
        .arg("--config")
        .arg(&cfg)
        .env("RUST_LOG", "warn")
        .current_dir(dir.path())
        .output()
        .expect("runuser");
    let err = String::from_utf8_lossy(&out.stderr);
    println!("uid {uid} `halc run` against root's plant-sim: {err}");
    assert_eq!(out.status.code(), Some(1), "{err}");
    let mentions_permissions = ["permission", "another user", "Insufficient"]
        .iter()
        .any(|w| err.contains(w));
    assert!(mentions_permissions, "the error says why: {err}");

    // The plant never saw a command and never enabled.
    assert!(plant.running(), "{}", plant.output());
    plant.signal(libc::SIGTERM);
    assert_eq!(plant.wait(SOON).code(), Some(0), "{}", plant.output());
    let log = complete_log(&plant_log(dir.path(), "pp"));
    assert_eq!(plant_summary(&log)["commands"], 0);
}
