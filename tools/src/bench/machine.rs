//! What the benchmark ran on: CPU, cores, kernel and its preemption model, the RT-relevant
//! system settings, and the date. Read from `/proc`, `/sys` and `uname(2)`; anything unreadable
//! is reported as unknown rather than failing the benchmark.

use std::time::{SystemTime, UNIX_EPOCH};

use serde::Serialize;

/// The machine the figures were measured on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MachineInfo {
    /// UTC date and time of the run, `YYYY-MM-DD HH:MM:SS UTC`.
    pub date_utc: String,
    /// Host name.
    pub host: String,
    /// CPU model name (`/proc/cpuinfo`).
    pub cpu_model: String,
    /// Online CPUs.
    pub cpus: usize,
    /// The CPU flags say this is a virtual machine (`hypervisor`).
    pub virtual_machine: bool,
    /// Kernel release (`uname -r`).
    pub kernel_release: String,
    /// Kernel version string (`uname -v`), which names the preemption model.
    pub kernel_version: String,
    /// PREEMPT_RT kernel (`/sys/kernel/realtime` is 1, or `uname -v` says `PREEMPT_RT`).
    pub preempt_rt: bool,
    /// Isolated CPUs (`/sys/devices/system/cpu/isolated`; empty: none).
    pub isolated_cpus: String,
    /// Clock source (`/sys/devices/system/clocksource/clocksource0/current_clocksource`).
    pub clocksource: String,
    /// Effective user id (0: root, may set `SCHED_FIFO` and lock memory).
    pub euid: u32,
    /// `RLIMIT_RTPRIO` soft limit (`None`: unlimited).
    pub rtprio_limit: Option<u64>,
    /// `RLIMIT_MEMLOCK` soft limit [bytes] (`None`: unlimited).
    pub memlock_limit_bytes: Option<u64>,
    /// Kernel command line (`/proc/cmdline`).
    pub cmdline: String,
    /// Total memory [MiB].
    pub memory_mib: u64,
    /// Load average over the last minute when the benchmark started.
    pub load_avg_1min: f64,
}

fn read_trimmed(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_owned())
}

fn utsname_field(f: impl Fn(&libc::utsname) -> &[libc::c_char]) -> String {
    // SAFETY: utsname is plain data; uname fills it with NUL-terminated strings.
    let mut u: libc::utsname = unsafe { std::mem::zeroed() };
    if unsafe { libc::uname(&mut u) } != 0 {
        return "unknown".into();
    }
    let field = f(&u);
    let bytes: Vec<u8> = field
        .iter()
        .take_while(|&&c| c != 0)
        .map(|&c| c as u8)
        .collect();
    String::from_utf8_lossy(&bytes).into_owned()
}

fn rlimit(resource: libc::__rlimit_resource_t) -> Option<u64> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `r` is a valid out-pointer.
    if unsafe { libc::getrlimit(resource, &mut r) } != 0 || r.rlim_cur == libc::RLIM_INFINITY {
        return None;
    }
    Some(r.rlim_cur)
}

/// `YYYY-MM-DD HH:MM:SS UTC` of `unix_s` seconds since the epoch.
pub fn format_utc(unix_s: u64) -> String {
    // H. Hinnant's civil_from_days.
    let z = (unix_s / 86_400) as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    let t = unix_s % 86_400;
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC",
        t / 3600,
        t / 60 % 60,
        t % 60
    )
}

impl MachineInfo {
    /// Reads the machine's description now.
    pub fn read() -> Self {
        let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let cpu_model = cpuinfo
            .lines()
            .find(|l| l.starts_with("model name"))
            .and_then(|l| l.split(':').nth(1))
            .map_or_else(|| "unknown".into(), |s| s.trim().to_owned());
        let virtual_machine = cpuinfo
            .lines()
            .find(|l| l.starts_with("flags"))
            .is_some_and(|l| l.split_whitespace().any(|f| f == "hypervisor"));
        let kernel_version = utsname_field(|u| &u.version);
        let preempt_rt = read_trimmed("/sys/kernel/realtime").is_some_and(|s| s == "1")
            || kernel_version.contains("PREEMPT_RT");
        let memory_mib = std::fs::read_to_string("/proc/meminfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("MemTotal:"))
                    .and_then(|l| l.split_whitespace().nth(1))
                    .and_then(|v| v.parse::<u64>().ok())
            })
            .map_or(0, |kib| kib / 1024);
        let load_avg_1min = read_trimmed("/proc/loadavg")
            .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
            .unwrap_or(0.0);
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        Self {
            date_utc: format_utc(now),
            host: utsname_field(|u| &u.nodename),
            cpu_model,
            cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
            virtual_machine,
            kernel_release: utsname_field(|u| &u.release),
            kernel_version,
            preempt_rt,
            isolated_cpus: read_trimmed("/sys/devices/system/cpu/isolated").unwrap_or_default(),
            clocksource: read_trimmed(
                "/sys/devices/system/clocksource/clocksource0/current_clocksource",
            )
            .unwrap_or_else(|| "unknown".into()),
            // SAFETY: geteuid has no preconditions.
            euid: unsafe { libc::geteuid() },
            rtprio_limit: rlimit(libc::RLIMIT_RTPRIO),
            memlock_limit_bytes: rlimit(libc::RLIMIT_MEMLOCK),
            cmdline: read_trimmed("/proc/cmdline").unwrap_or_default(),
            memory_mib,
            load_avg_1min,
        }
    }

    /// The preemption model named by the kernel version (`PREEMPT_RT`, `PREEMPT_DYNAMIC`,
    /// `PREEMPT`, ...), or `unknown`.
    pub fn preemption_model(&self) -> &str {
        [
            "PREEMPT_RT",
            "PREEMPT_DYNAMIC",
            "PREEMPT_VOLUNTARY",
            "PREEMPT",
        ]
        .into_iter()
        .find(|m| self.kernel_version.contains(m))
        .unwrap_or("unknown")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_dates_are_formatted_from_unix_seconds() {
        assert_eq!(format_utc(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(format_utc(1_706_745_599), "2024-01-31 23:59:59 UTC");
        assert_eq!(format_utc(1_709_164_800), "2024-02-29 00:00:00 UTC");
    }

    #[test]
    fn the_machine_reads_with_at_least_one_cpu_and_a_kernel_release() {
        let m = MachineInfo::read();
        assert!(m.cpus >= 1);
        assert!(!m.kernel_release.is_empty() && m.kernel_release != "unknown");
        assert!(m.date_utc.ends_with(" UTC"));
    }
}
