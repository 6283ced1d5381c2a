//! The test rig of the emulated EtherCAT drives (testing/ecat-emulator), for its tests, the
//! bridge's tests and `halc bench`: a network namespace with a veth pair (`ecm0` for the
//! MainDevice, `ecs0` for the drives), the emulator process in it with its control channel,
//! moving a thread into the namespace, and the root check. Needs root (`ip netns`, veth,
//! AF_PACKET); [`can_run`] says why a test is skipped. std and libc only.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::os::fd::AsRawFd;
use std::path::Path;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::Duration;

/// Interface of the MainDevice end.
pub const MAIN_IF: &str = "ecm0";
/// Interface of the SubDevice end (the emulator).
pub const SUB_IF: &str = "ecs0";

/// Prints why a test is skipped, past the test harness's output capture (which takes only the
/// print macros), so the line shows for a passing test too.
fn skip(test: &str, why: &str) {
    let _ = writeln!(std::io::stderr(), "SKIP {test}: {why}");
}

/// Whether the tests can run here; prints why not.
pub fn can_run(test: &str) -> bool {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        skip(test, "needs root for ip netns, veth and AF_PACKET sockets");
        return false;
    }
    if Command::new("ip").arg("-V").output().is_err() {
        skip(test, "the ip tool (iproute2) is not installed");
        return false;
    }
    true
}

fn ip(args: &[&str]) {
    let out = Command::new("ip").args(args).output().expect("run ip");
    assert!(
        out.status.success(),
        "ip {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A network namespace holding a veth pair `ecm0` <-> `ecs0`; deleted on drop (also when the
/// test fails), which removes the pair.
pub struct Netns {
    pub name: String,
}

impl Netns {
    pub fn create(tag: &str) -> Self {
        remove_stale_namespaces();
        let name = format!("halc-ecat-{}-{tag}", std::process::id());
        // A leftover of an earlier run with the same pid would make `add` fail.
        let _ = Command::new("ip").args(["netns", "del", &name]).output();
        ip(&["netns", "add", &name]);
        let ns = Self { name };
        ip(&[
            "-n", &ns.name, "link", "add", MAIN_IF, "type", "veth", "peer", "name", SUB_IF,
        ]);
        for dev in [MAIN_IF, SUB_IF] {
            ip(&["-n", &ns.name, "link", "set", dev, "up"]);
        }
        wait_until_up(&ns);
        ns
    }
}

/// Deletes the namespaces of earlier test runs that were killed before their `Drop` ran
/// (`halc-ecat-<pid>-*` whose process is gone).
fn remove_stale_namespaces() {
    let Ok(out) = Command::new("ip").args(["netns", "list"]).output() else {
        return;
    };
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let Some(name) = line.split_whitespace().next() else {
            continue;
        };
        let Some(pid) = name
            .strip_prefix("halc-ecat-")
            .and_then(|rest| rest.split('-').next())
            .and_then(|pid| pid.parse::<u32>().ok())
        else {
            continue;
        };
        if pid != std::process::id() && !std::path::Path::new(&format!("/proc/{pid}")).exists() {
            let _ = Command::new("ip").args(["netns", "del", name]).output();
        }
    }
}

/// `ip link set up` returns before the kernel has the carrier up (link watch runs later, later
/// still on a loaded machine); frames sent before are dropped. Waits for both ends.
pub fn wait_until_up(ns: &Netns) {
    for dev in [MAIN_IF, SUB_IF] {
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        loop {
            let out = Command::new("ip")
                .args(["-n", &ns.name, "-o", "link", "show", "dev", dev])
                .output()
                .expect("ip link show");
            if String::from_utf8_lossy(&out.stdout).contains("state UP") {
                break;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "{dev} not up after 5 s"
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        let _ = Command::new("ip")
            .args(["netns", "del", &self.name])
            .output();
    }
}

/// The emulator process inside the namespace; killed on drop.
pub struct Emulator {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl Emulator {
    pub fn start(binary: &Path, ns: &Netns, subdevices: u16) -> Self {
        Self::start_with(binary, ns, &["--subdevices", &subdevices.to_string()])
    }

    /// The emulator on `ecs0` with these further arguments.
    pub fn start_with(binary: &Path, ns: &Netns, args: &[&str]) -> Self {
        let mut child = Command::new("ip")
            .args(["netns", "exec", &ns.name])
            .arg(binary)
            .args(["--interface", SUB_IF])
            .args(args)
            // The emulator logs to the inherited stderr: errors only, unless asked for.
            .env(
                "RUST_LOG",
                std::env::var("ECAT_EMULATOR_LOG").unwrap_or_else(|_| "error".into()),
            )
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .expect("start the emulator");
        let stdin = child.stdin.take().expect("stdin");
        let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
        let mut line = String::new();
        stdout.read_line(&mut line).expect("read the ready line");
        assert!(
            line.starts_with("ready "),
            "emulator did not start: {line:?}"
        );
        Self {
            child,
            stdin,
            stdout,
        }
    }

    /// Sends a control command; returns the lines of the answer up to and including the final
    /// `ok`/`error` line.
    pub fn command(&mut self, command: &str) -> Vec<String> {
        writeln!(self.stdin, "{command}").expect("write a command");
        self.stdin.flush().expect("flush");
        let mut lines = Vec::new();
        loop {
            let mut line = String::new();
            let n = self.stdout.read_line(&mut line).expect("read an answer");
            assert!(n > 0, "emulator closed its stdout");
            let done = line.starts_with("ok") || line.starts_with("error");
            lines.push(line.trim_end().to_string());
            if done {
                return lines;
            }
        }
    }

    /// The `status` lines as key -> value maps, one per SubDevice.
    pub fn status(&mut self) -> Vec<HashMap<String, String>> {
        self.command("status")
            .iter()
            .filter(|l| l.starts_with("status "))
            .map(|l| {
                l.split_whitespace()
                    .skip(1)
                    .filter_map(|kv| kv.split_once('='))
                    .map(|(k, v)| (k.to_string(), v.to_string()))
                    .collect()
            })
            .collect()
    }
}

impl Emulator {
    /// Waits for the process to end (after `quit`); its exit status.
    pub fn wait(mut self) -> std::process::ExitStatus {
        self.child.wait().expect("wait for the emulator")
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Moves the calling thread (only it) into the network namespace `name`.
pub fn enter_namespace(name: &str) {
    let file = std::fs::File::open(format!("/var/run/netns/{name}")).expect("open the namespace");
    // SAFETY: `file` is an open namespace descriptor; setns only moves this thread.
    let rc = unsafe { libc::setns(file.as_raw_fd(), libc::CLONE_NEWNET) };
    assert_eq!(rc, 0, "setns: {}", std::io::Error::last_os_error());
}
