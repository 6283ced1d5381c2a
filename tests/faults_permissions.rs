//! Another local user (issue 7, row 10; issue 14): with iceoryx2 0.10's defaults the shared
//! memory and service files are private to the user that created them, so a second (non-root)
//! user cannot open the robot's services at all: its `halc run` fails with a clear error and the
//! plant never sees a command. The one file iceoryx2 opens to everyone, the node counter in
//! `/dev/shm`, is made private by halc, and a counter planted by another user is refused by
//! name. Needs root (to run a process as another user); otherwise the tests print why they did
//! not run and pass.
//!
//! The other user is `nobody` when the host has it (nothing is added to the host); otherwise a
//! system user is created for the test and removed again. What that user runs is copied to a
//! fresh `0755` directory under `/tmp`, so the tests work wherever the checkout is (a clone in a
//! `0700` directory is closed to other users).

use std::os::unix::fs::{MetadataExt as _, PermissionsExt as _};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};

use crate::faults_support::*;

/// Used when the host has no `nobody`; created for the test and removed after it.
const FALLBACK_USER: &str = "halc-fault-test";

/// The unprivileged user the tests run things as.
struct OtherUser {
    name: &'static str,
    uid: u32,
    /// We added it to the host: remove it on drop.
    created: bool,
}

impl Drop for OtherUser {
    fn drop(&mut self) {
        if self.created {
            let _ = Command::new("userdel").arg(self.name).status();
        }
    }
}

fn uid_of(name: &str) -> Option<u32> {
    Command::new("id")
        .args(["-u", name])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8_lossy(&o.stdout).trim().parse().ok())
}

/// `nobody`, or a system user created for the test; `Err` (with the reason) if impossible.
fn other_user() -> Result<OtherUser, String> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return Err("not root: cannot run a process as a second user".into());
    }
    if let Some(uid) = uid_of("nobody").filter(|&uid| uid != 0) {
        return Ok(OtherUser {
            name: "nobody",
            uid,
            created: false,
        });
    }
    if let Some(uid) = uid_of(FALLBACK_USER) {
        // Left by an older run of these tests: use it, and leave it.
        return Ok(OtherUser {
            name: FALLBACK_USER,
            uid,
            created: false,
        });
    }
    let created = Command::new("useradd")
        .args([
            "--system",
            "--no-create-home",
            "--shell",
            "/usr/sbin/nologin",
        ])
        .arg(FALLBACK_USER)
        .status()
        .map_err(|e| format!("no `nobody` and useradd unavailable: {e}"))?;
    if !created.success() {
        return Err(format!(
            "no `nobody` and useradd {FALLBACK_USER} failed: {created}"
        ));
    }
    let uid = uid_of(FALLBACK_USER).ok_or_else(|| format!("{FALLBACK_USER} has no uid"))?;
    Ok(OtherUser {
        name: FALLBACK_USER,
        uid,
        created: true,
    })
}

/// A fresh directory under `/tmp` (not `$TMPDIR`, which may be closed to others), mode `0755`,
/// with copies of the binaries the other user runs.
fn shared_dir() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::Builder::new()
        .prefix("halc-perm-")
        .tempdir_in("/tmp")
        .unwrap();
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    let exe = dir.path().join("halc");
    std::fs::copy(halc_exe(), &exe).unwrap();
    std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
    (dir, exe)
}

/// Runs `args` as `user` in `dir`.
fn run_as(user: &OtherUser, dir: &Path, program: &Path, args: &[&str]) -> Output {
    Command::new("runuser")
        .args(["-u", user.name, "--"])
        .arg(program)
        .args(args)
        .env("RUST_LOG", "warn")
        .current_dir(dir)
        .output()
        .expect("runuser")
}

/// Mode bits of a file (its `meta`) that give access to the group or others.
fn shared_bits(meta: &std::fs::Metadata) -> u32 {
    meta.permissions().mode() & 0o077
}

#[test]
fn another_local_user_cannot_open_the_robots_services_and_the_plant_sees_no_command() {
    let user = match other_user() {
        Ok(user) => user,
        Err(why) => {
            println!("skipped: {why}");
            return;
        }
    };
    let (dir, exe) = shared_dir();
    // The other user must be able to read the config.
    let robot = unique_robot("perm");
    let config = robust_config(&robot);
    let cfg = write(dir.path(), "cfg", &config);
    std::fs::set_permissions(&cfg, std::fs::Permissions::from_mode(0o644)).unwrap();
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
        // The node counter included (iceoryx2 creates it 0666; halc makes it private).
        assert_eq!(shared_bits(&meta), 0, "{} is shared", path.display());
        checked += 1;
    }
    assert!(
        checked > 0,
        "found the iceoryx2 shared memory files in /dev/shm"
    );

    let out = run_as(
        &user,
        dir.path(),
        &exe,
        &[
            "run",
            "--fast",
            "--no-record",
            "--drive-timeout",
            "3",
            "--config",
            cfg.to_str().unwrap(),
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    println!(
        "{} (uid {}) `halc run` against root's plant-sim: {err}",
        user.name, user.uid
    );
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

/// A private iceoryx2 domain for one test: `dir/config/iceoryx2.toml` (found by every process
/// started in `dir`) with its own `global.prefix` and root path, so the test's node counter is
/// not the one the other tests of the harness use. Removes the domain's `/dev/shm` files on drop.
struct Domain {
    prefix: String,
}

impl Domain {
    fn new(dir: &Path) -> Domain {
        static N: AtomicU32 = AtomicU32::new(0);
        let prefix = format!(
            "iox2_hp{}x{}_",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        let domain = Domain { prefix };
        domain.write_config(dir);
        domain
    }

    fn write_config(&self, dir: &Path) {
        std::fs::create_dir_all(dir.join("config")).unwrap();
        let root = dir.join(format!("{}root/", self.prefix));
        std::fs::write(
            dir.join("config/iceoryx2.toml"),
            format!(
                "[global]\nprefix = \"{}\"\nroot-path = \"{}\"\n",
                self.prefix,
                root.display()
            ),
        )
        .unwrap();
    }

    /// The domain's node counter files in `/dev/shm`.
    fn counters(&self) -> Vec<PathBuf> {
        let mut found: Vec<PathBuf> = std::fs::read_dir("/dev/shm")
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| {
                let name = p.file_name().unwrap().to_string_lossy();
                name.starts_with(&self.prefix) && name.ends_with(".global_mgmt")
            })
            .collect();
        found.sort();
        found
    }
}

impl Drop for Domain {
    fn drop(&mut self) {
        if let Ok(entries) = std::fs::read_dir("/dev/shm") {
            for e in entries.filter_map(|e| e.ok()) {
                if e.file_name().to_string_lossy().starts_with(&self.prefix) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }
}

/// `halc launch --fast` of a short run in `dir` (so in `dir`'s iceoryx2 domain) as `stem`.
fn launch_in(dir: &Path, cfg: &Path, stem: &str) -> Output {
    let mut cmd = halc_cmd(&["launch", "--fast", "--drive-timeout", "30", "--config"]);
    cmd.arg(cfg)
        .arg("--out-dir")
        .arg(dir.join("out"))
        .args(["--log-name", stem])
        .current_dir(dir);
    crate::support::output_within(cmd, SOON)
}

#[test]
fn another_local_user_can_neither_corrupt_nor_plant_the_iceoryx2_node_counter() {
    let user = match other_user() {
        Ok(user) => user,
        Err(why) => {
            println!("skipped: {why}");
            return;
        }
    };
    let (dir, _exe) = shared_dir();
    let mut config = robust_config(&unique_robot("ctr"));
    config.run.duration_s = 0.2;
    let cfg = write(dir.path(), "cfg", &config);
    let domain = Domain::new(dir.path());

    let first = launch_in(dir.path(), &cfg, "a");
    assert_eq!(
        first.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let counters = domain.counters();
    assert_eq!(counters.len(), 1, "one node counter: {counters:?}");
    let counter = &counters[0];
    let meta = std::fs::metadata(counter).unwrap();
    assert_eq!(meta.uid(), 0, "{}", counter.display());
    assert_eq!(
        shared_bits(&meta),
        0,
        "{} is mode {:o}: other users could write it",
        counter.display(),
        meta.permissions().mode() & 0o777
    );

    // The attack of issue 14: another user writes 16 bytes into the counter.
    let sh = Path::new("/bin/sh");
    let script = "printf 0123456789abcdef > \"$0\"";
    let write = run_as(
        &user,
        dir.path(),
        sh,
        &["-c", script, counter.to_str().unwrap()],
    );
    assert!(!write.status.success(), "{} wrote the counter", user.name);
    let second = launch_in(dir.path(), &cfg, "b");
    assert_eq!(
        second.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&second.stderr)
    );

    // Our own counter corrupted anyway (e.g. while an older halc left it open): repaired.
    std::fs::write(counter, b"0123456789abcdef").unwrap();
    let third = launch_in(dir.path(), &cfg, "c");
    assert_eq!(
        third.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&third.stderr)
    );

    // A counter the other user created first (a predictable name) is refused, by name.
    let planted_domain = Domain::new(dir.path());
    let name = counter.file_name().unwrap().to_string_lossy();
    let planted =
        Path::new("/dev/shm").join(name.replacen(&domain.prefix, &planted_domain.prefix, 1));
    let plant_script = "umask 0; printf 0123456789abcdef > \"$0\"";
    let made = run_as(
        &user,
        dir.path(),
        sh,
        &["-c", plant_script, planted.to_str().unwrap()],
    );
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let refused = launch_in(dir.path(), &cfg, "d");
    let err = String::from_utf8_lossy(&refused.stderr);
    println!("launch with a counter planted by {}: {err}", user.name);
    assert_eq!(refused.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&planted.display().to_string()) && err.contains("belongs to uid"),
        "names the file and its owner: {err}"
    );
    drop(planted_domain);
    drop(domain);
}
