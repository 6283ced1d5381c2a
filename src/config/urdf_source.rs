//! Where a config's URDF text comes from: the files on disk, or the copies a log carries.
//!
//! A URDF is read once, when the config is resolved, into a [`UrdfFile`] (its absolute path and
//! its exact text). Everything after that (the checks of resolution, the experiment's models, the
//! copies a log embeds) parses that text, so a run, its log and its replay use the same bytes
//! whatever happens to the file later. A stored config (a log's) is resolved from
//! [`UrdfSource::Stored`]: the log's copies, by the path the config names, with the file on disk
//! only for a URDF the log has no copy of (logs written before logs carried them).

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::Vector3;

use crate::model::urdf::{parse_urdf_with, UrdfArm, UrdfError, UrdfOptions};

/// A URDF file a config names and the text it was read as.
#[derive(Clone, PartialEq, Eq)]
pub struct UrdfFile {
    path: PathBuf,
    text: Arc<str>,
}

impl UrdfFile {
    /// `text` as the content of `path`.
    pub fn new(path: PathBuf, text: impl Into<Arc<str>>) -> Self {
        Self {
            path,
            text: text.into(),
        }
    }

    /// The file, resolved and absolute (what a stored config names).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Its exact text, as read when the config was resolved (or as the log stored it).
    pub fn text(&self) -> &str {
        &self.text
    }

    /// The arm its text describes, with `gravity` [m/s^2] in the root link's frame and the joint
    /// selection `options`; errors name the path.
    pub fn load_with(
        &self,
        gravity: Vector3<f64>,
        options: &UrdfOptions,
    ) -> Result<UrdfArm, UrdfError> {
        parse_urdf_with(
            &self.text,
            &self.path.display().to_string(),
            gravity,
            options,
        )
    }
}

impl fmt::Debug for UrdfFile {
    // The text is kilobytes of XML: a config's debug output names the file and its size.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("UrdfFile")
            .field("path", &self.path)
            .field("bytes", &self.text.len())
            .finish()
    }
}

/// Where the URDF files a config names are read from when it is resolved.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum UrdfSource {
    /// The files on disk.
    #[default]
    Files,
    /// Copies of the files by the absolute path the config names (a log's, or those of a config
    /// resolved before); a file without a copy is read from disk.
    Stored(BTreeMap<PathBuf, Vec<u8>>),
}

impl UrdfSource {
    /// The copies of `files`.
    pub fn of<'a>(files: impl IntoIterator<Item = &'a UrdfFile>) -> Self {
        Self::Stored(
            files
                .into_iter()
                .map(|f| (f.path.clone(), f.text.as_bytes().to_vec()))
                .collect(),
        )
    }

    /// Whether the text of `path` comes from a stored copy rather than the file.
    pub fn has_copy(&self, path: &Path) -> bool {
        matches!(self, Self::Stored(copies) if copies.contains_key(path))
    }

    /// The text of `path`: its copy, or the file on disk. Not UTF-8 is a read error, as for a
    /// file.
    pub fn read(&self, path: &Path) -> Result<UrdfFile, UrdfError> {
        let read_error = |source| UrdfError::Read {
            path: path.to_path_buf(),
            source,
        };
        let text = match self {
            Self::Stored(copies) if copies.contains_key(path) => {
                String::from_utf8(copies[path].clone()).map_err(|e| {
                    read_error(std::io::Error::new(std::io::ErrorKind::InvalidData, e))
                })?
            }
            _ => std::fs::read_to_string(path).map_err(read_error)?,
        };
        Ok(UrdfFile::new(path.to_path_buf(), text))
    }
}
