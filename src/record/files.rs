//! The files and directories of a run (logs, the resolved config): who may read them, and that
//! an existing one is never overwritten.
//!
//! A controller log holds the whole run (config, trajectories, torques, estimates), so by
//! default everything halc creates is private to the user running it: files `0600`, the
//! directories halc creates `0700`. A team that shares logs names a group (`[record] group`):
//! files are then `0640` and created directories `0750`, both chowned to that group. A directory
//! that already exists keeps its owner and mode (it is the user's choice); the files in it still
//! get the modes above. The modes are set explicitly after creation, so the umask does not
//! matter.
//!
//! Files are created with `O_CREAT | O_EXCL` (`create_new`): a name that is taken fails with
//! [`LogFileError::Exists`] naming the file, also when another process created it a moment ago.
//! Log names (`--log-name`) are checked by [`check_log_name`] before anything is created.

use std::ffi::CString;
use std::fs::{DirBuilder, File, OpenOptions};
use std::io;
use std::os::unix::fs::{DirBuilderExt as _, OpenOptionsExt as _, PermissionsExt as _};
use std::path::{Path, PathBuf};

use thiserror::Error;

/// Who may read the files of a run (`[record] group`).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum LogAccess {
    /// The owner only: files `0600`, created directories `0700` (the default).
    #[default]
    Owner,
    /// The owner and the members of this group: files `0640`, created directories `0750`, both
    /// chowned to the group (the running user must be a member, or root).
    Group(String),
}

/// Creating a file or directory of a run failed.
#[derive(Debug, Error)]
pub enum LogFileError {
    /// The file exists: halc never overwrites a log or a resolved config.
    #[error(
        "{path} already exists: halc never overwrites a log (choose another --log-name, or move \
         the old file away)"
    )]
    Exists {
        /// The existing file.
        path: PathBuf,
    },
    /// The OS refused to create the file or directory.
    #[error("cannot create {path}")]
    Create {
        /// The file or directory.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// `[record] group` names no group of this host.
    #[error("record.group: there is no group `{group}` on this host")]
    UnknownGroup {
        /// The configured group.
        group: String,
    },
    /// Setting the group or the mode of a new file or directory failed.
    #[error("cannot give {path} to group `{group}` (mode {mode:o})")]
    Permissions {
        /// The file or directory.
        path: PathBuf,
        /// The configured group (`-` for the owner-only default).
        group: String,
        /// The mode it should have had.
        mode: u32,
        /// The OS error.
        source: io::Error,
    },
}

impl LogAccess {
    /// From `[record] group` (`None`: owner only).
    pub fn from_group(group: Option<&str>) -> Self {
        group.map_or(LogAccess::Owner, |g| LogAccess::Group(g.to_owned()))
    }

    /// Mode of the files halc creates.
    pub fn file_mode(&self) -> u32 {
        match self {
            LogAccess::Owner => 0o600,
            LogAccess::Group(_) => 0o640,
        }
    }

    /// Mode of the directories halc creates.
    pub fn dir_mode(&self) -> u32 {
        match self {
            LogAccess::Owner => 0o700,
            LogAccess::Group(_) => 0o750,
        }
    }

    fn group_name(&self) -> String {
        match self {
            LogAccess::Owner => "-".to_owned(),
            LogAccess::Group(g) => g.clone(),
        }
    }

    fn gid(&self) -> Result<Option<u32>, LogFileError> {
        match self {
            LogAccess::Owner => Ok(None),
            LogAccess::Group(group) => {
                group_id(group)
                    .map(Some)
                    .ok_or_else(|| LogFileError::UnknownGroup {
                        group: group.clone(),
                    })
            }
        }
    }

    /// Creates `path`, which must not exist, with this access (see the module docs).
    pub fn create_file(&self, path: &Path) -> Result<File, LogFileError> {
        let gid = self.gid()?;
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(self.file_mode())
            .open(path)
            .map_err(|source| match source.kind() {
                io::ErrorKind::AlreadyExists => LogFileError::Exists {
                    path: path.to_path_buf(),
                },
                _ => LogFileError::Create {
                    path: path.to_path_buf(),
                    source,
                },
            })?;
        let permissions = |source| LogFileError::Permissions {
            path: path.to_path_buf(),
            group: self.group_name(),
            mode: self.file_mode(),
            source,
        };
        if let Some(gid) = gid {
            std::os::unix::fs::fchown(&file, None, Some(gid)).map_err(permissions)?;
        }
        // Exactly this mode, whatever the umask.
        file.set_permissions(std::fs::Permissions::from_mode(self.file_mode()))
            .map_err(permissions)?;
        Ok(file)
    }

    /// Writes `contents` to `path`, which must not exist, with this access.
    pub fn write_new(&self, path: &Path, contents: &[u8]) -> Result<(), LogFileError> {
        use std::io::Write as _;
        let mut file = self.create_file(path)?;
        file.write_all(contents)
            .and_then(|()| file.sync_data())
            .map_err(|source| LogFileError::Create {
                path: path.to_path_buf(),
                source,
            })
    }

    /// Creates `dir` and its missing parents with this access; existing ones are left as they
    /// are.
    pub fn create_dir(&self, dir: &Path) -> Result<(), LogFileError> {
        if dir.as_os_str().is_empty() || dir.is_dir() {
            return Ok(());
        }
        let gid = self.gid()?;
        let missing: Vec<&Path> = dir.ancestors().take_while(|d| !d.exists()).collect();
        DirBuilder::new()
            .recursive(true)
            .mode(self.dir_mode())
            .create(dir)
            .map_err(|source| LogFileError::Create {
                path: dir.to_path_buf(),
                source,
            })?;
        for created in missing.iter().filter(|d| !d.as_os_str().is_empty()) {
            let permissions = |source| LogFileError::Permissions {
                path: created.to_path_buf(),
                group: self.group_name(),
                mode: self.dir_mode(),
                source,
            };
            if let Some(gid) = gid {
                std::os::unix::fs::chown(created, None, Some(gid)).map_err(permissions)?;
            }
            std::fs::set_permissions(created, std::fs::Permissions::from_mode(self.dir_mode()))
                .map_err(permissions)?;
        }
        Ok(())
    }
}

/// The id of group `name`, if the host has it.
pub fn group_id(name: &str) -> Option<u32> {
    let c_name = CString::new(name).ok()?;
    let mut buf = vec![0u8; 16 * 1024];
    // SAFETY: an all-zero `group` is a valid out-parameter (null pointers, id 0).
    let mut group: libc::group = unsafe { std::mem::zeroed() };
    let mut result: *mut libc::group = std::ptr::null_mut();
    // SAFETY: every pointer is valid for the call and `buf` is as long as we say.
    let rc = unsafe {
        libc::getgrnam_r(
            c_name.as_ptr(),
            &mut group,
            buf.as_mut_ptr().cast(),
            buf.len(),
            &mut result,
        )
    };
    (rc == 0 && !result.is_null()).then_some(group.gr_gid)
}

/// A `--log-name` that cannot be used as a file stem.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("invalid log name {name:?}: {reason} (use letters, digits, `_`, `-`, `.`, not starting with `.`)")]
pub struct LogNameError {
    /// The name given.
    pub name: String,
    /// Why it is refused.
    pub reason: &'static str,
}

/// Longest log name [bytes] (the file names add at most `-controller-0000.mcap`).
pub const MAX_LOG_NAME_LEN: usize = 200;

/// Checks a log name (the stem of `<stem>.toml`, `<stem>-controller.mcap`, ...): not empty, no
/// path separator, not `.`/`..`-like, no leading dot (a hidden file), no control characters.
pub fn check_log_name(name: &str) -> Result<(), LogNameError> {
    let refuse = |reason| {
        Err(LogNameError {
            name: name.to_owned(),
            reason,
        })
    };
    if name.is_empty() {
        return refuse("it is empty");
    }
    if name.len() > MAX_LOG_NAME_LEN {
        return refuse("it is longer than 200 bytes");
    }
    if name.contains('/') || name.contains('\\') {
        return refuse("it contains a path separator (the directory is --out-dir)");
    }
    if name.contains("..") {
        return refuse("it contains `..`");
    }
    if name.starts_with('.') {
        return refuse("it starts with `.` (a hidden file)");
    }
    if name.chars().any(char::is_control) {
        return refuse("it contains a control character");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_log_names_are_refused_and_ordinary_ones_accepted() {
        for bad in [
            "", "../x", "a/b", "..", ".hidden", "a\nb", "a\u{7f}", "x..y", "a\\b",
        ] {
            assert!(check_log_name(bad).is_err(), "{bad:?}");
        }
        for good in ["run-1", "paper_arm-20240101-000000", "exp.v2", "ä"] {
            assert_eq!(check_log_name(good), Ok(()), "{good:?}");
        }
    }

    #[test]
    fn a_new_file_is_owner_only_whatever_the_umask_and_an_existing_one_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("a/b");
        LogAccess::Owner.create_dir(&sub).unwrap();
        for d in [dir.path().join("a"), sub.clone()] {
            let mode = std::fs::metadata(&d).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, 0o700, "{}", d.display());
        }
        let path = sub.join("x.mcap");
        LogAccess::Owner.write_new(&path, b"1").unwrap();
        let mode = std::fs::metadata(&path).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o600);
        match LogAccess::Owner.write_new(&path, b"2") {
            Err(LogFileError::Exists { path: p }) => assert_eq!(p, path),
            other => panic!("{other:?}"),
        }
        assert_eq!(std::fs::read(&path).unwrap(), b"1");
    }

    #[test]
    fn an_unknown_group_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let access = LogAccess::Group("no-such-group-halc".into());
        let err = access.write_new(&dir.path().join("x"), b"").unwrap_err();
        assert!(err.to_string().contains("no-such-group-halc"), "{err}");
    }
}
