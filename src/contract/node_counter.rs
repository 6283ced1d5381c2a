//! The iceoryx2 node counter: checked (and made private) before and after every node halc
//! creates.
//!
//! iceoryx2 0.10 numbers nodes from one counter in POSIX shared memory,
//! `/dev/shm/<prefix><type hash>_node.<major>_<minor>_<patch><global_mgmt_suffix>` (default
//! `/dev/shm/iox2_9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt`, 16
//! bytes: the iceoryx2 version as a `u64`, then the `u32` counter). It is created by the first
//! node of any process on the host (`GlobalManagementSegment::open_or_create`, with
//! `enable_global_access(true)`), so its mode is `0666` and it outlives every process. Any local
//! user can then overwrite it, and every later node creation fails with
//! `UnableToGenerateUniqueNodeId` (the version word no longer matches) until the file is
//! removed.
//!
//! [`create_node`] guards it: before creating the node, a counter owned by another user is
//! refused ([`ContractOpenError::NodeCounterForeign`], naming the file: that user can rewrite it
//! at any time), and our own counter that is open to others is made `0600`; a counter of ours
//! whose content is not iceoryx2's (corrupted while it was open) is removed, so iceoryx2 creates
//! a fresh one (node ids also carry the pid and the creation time, so restarting the count
//! creates no duplicate). After creating the node the check runs again, so a counter that
//! iceoryx2 has just created `0666` is private from then on.
//!
//! What remains: between iceoryx2 creating the counter and our `chmod` (microseconds, once per
//! host boot) another user could open it and keep the descriptor; a counter made private also
//! locks out iceoryx2 applications of other users that use the same prefix (give them, or halc,
//! a distinct `global.prefix`).

use std::fs::File;
use std::io::Read as _;
use std::os::unix::fs::{MetadataExt as _, OpenOptionsExt as _, PermissionsExt as _};
use std::path::{Path, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::prelude::{ipc, NodeName, SemanticString as _, SignalHandlingMode};

use super::error::ContractOpenError;

/// Where POSIX shared memory lives on Linux.
const SHM_DIR: &str = "/dev/shm";

/// Creates an iceoryx2 node named `name` (signal handling off), guarding the node counter
/// before and after (see the module docs).
pub fn create_node(name: &NodeName) -> Result<Node<ipc::Service>, ContractOpenError> {
    let config = Config::global_config();
    guard_node_counter(config)?;
    let node = NodeBuilder::new()
        .name(name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|source| ContractOpenError::NodeCreation { source })?;
    guard_node_counter(config)?;
    Ok(node)
}

/// The node counter files of iceoryx2 config `config` that exist (one per iceoryx2 version
/// that has run on this host with this prefix), with the version each names.
pub fn node_counter_files(config: &Config) -> Vec<(PathBuf, u64)> {
    let prefix = String::from_utf8_lossy(config.global.prefix.as_bytes()).into_owned();
    let suffix =
        String::from_utf8_lossy(config.global.node.global_mgmt_suffix.as_bytes()).into_owned();
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return Vec::new();
    };
    let mut files: Vec<_> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let version = counter_version(&name, &prefix, &suffix)?;
            Some((e.path(), version))
        })
        .collect();
    files.sort();
    files
}

/// The version (iceoryx2's `PackageVersion::to_u64`) named by `name` if `name` is a node
/// counter file of `prefix` and `suffix`: `<prefix><40 hex digits>_node.<maj>_<min>_<patch><suffix>`.
fn counter_version(name: &str, prefix: &str, suffix: &str) -> Option<u64> {
    let rest = name.strip_prefix(prefix)?.strip_suffix(suffix)?;
    let (hash, version) = rest.split_once("_node.")?;
    if hash.len() != 40 || !hash.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    let mut parts = version.split('_').map(|p| p.parse::<u16>().ok());
    let (major, minor, patch) = (parts.next()??, parts.next()??, parts.next()??);
    if parts.next().is_some() {
        return None;
    }
    Some((u64::from(major) << 32) | (u64::from(minor) << 16) | u64::from(patch))
}

/// Refuses a counter owned by another user, makes ours private, removes ours if corrupted.
pub fn guard_node_counter(config: &Config) -> Result<(), ContractOpenError> {
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    for (path, version) in node_counter_files(config) {
        guard_one(&path, version, me)?;
    }
    Ok(())
}

fn guard_one(path: &Path, version: u64, me: u32) -> Result<(), ContractOpenError> {
    let repair = |reason: String| ContractOpenError::NodeCounterRepair {
        path: path.to_path_buf(),
        reason,
    };
    // O_NOFOLLOW: a symlink planted in /dev/shm is not followed (iceoryx2's shm_open does not
    // follow it either); the checks below are on the opened file itself.
    let mut file = match std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
        .open(path)
    {
        Ok(file) => file,
        // Removed meanwhile (a clean-up): nothing to guard.
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        // Not ours and not readable by us: certainly not ours to use.
        Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => {
            let owner = std::fs::symlink_metadata(path).map_or(u32::MAX, |m| m.uid());
            return Err(foreign(path, owner, me));
        }
        Err(e) => return Err(repair(format!("cannot open it: {e}"))),
    };
    let meta = file
        .metadata()
        .map_err(|e| repair(format!("cannot stat it: {e}")))?;
    if !meta.file_type().is_file() || meta.uid() != me {
        return Err(foreign(path, meta.uid(), me));
    }
    let mode = meta.permissions().mode() & 0o7777;
    if mode & 0o400 == 0 {
        // Write-only: iceoryx2 is initialising it right now (it sets the final mode last).
        return Ok(());
    }
    if mode & 0o077 != 0 {
        file.set_permissions(std::fs::Permissions::from_mode(mode & 0o700))
            .map_err(|e| repair(format!("cannot make it private (mode {mode:o}): {e}")))?;
        tracing::info!(
            counter = %path.display(),
            "iceoryx2 node counter was mode {mode:o}: made it private to its owner (0600)"
        );
    }
    if !content_is_iceoryx2s(&mut file, version) {
        drop(file);
        match std::fs::remove_file(path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => {
                return Err(repair(format!(
                    "it is corrupted and cannot be removed: {e}"
                )))
            }
        }
        tracing::warn!(
            counter = %path.display(),
            "iceoryx2 node counter was corrupted (not written by iceoryx2): removed it, \
             iceoryx2 creates a fresh one"
        );
    }
    Ok(())
}

/// Whether `file` starts with the version word iceoryx2 writes.
fn content_is_iceoryx2s(file: &mut File, version: u64) -> bool {
    let mut word = [0u8; 8];
    file.read_exact(&mut word).is_ok() && u64::from_ne_bytes(word) == version
}

fn foreign(path: &Path, owner: u32, me: u32) -> ContractOpenError {
    ContractOpenError::NodeCounterForeign {
        path: path.to_path_buf(),
        owner,
        me,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_counter_file_name_is_recognised_with_its_version() {
        let name = "iox2_9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt";
        assert_eq!(
            counter_version(name, "iox2_", ".global_mgmt"),
            Some(10 << 16)
        );
        // Another prefix's counter, a service file, a short hash: not ours to check.
        for other in [
            "iox2_t1_9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt",
            "iox2_9204dd183d1c4d8e1ff592a30766ffa6765aa8b5.dynamic",
            "iox2_9204dd_node.0_10_0.global_mgmt",
        ] {
            assert_eq!(
                counter_version(other, "iox2_", ".global_mgmt"),
                None,
                "{other}"
            );
        }
    }
}
