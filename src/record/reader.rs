//! The one log reader (used by replay, report, plot and the tests). It reads a finished file
//! through its summary section (chunk indexes, metadata indexes) and an unfinished or crashed
//! file linearly. Either way every chunk is CRC-checked before any of its records is used, and
//! every record length is bounded by the file size and [`RECORD_LENGTH_LIMIT`]. Truncation and
//! corruption become warnings in the [`ReadReport`] (the damaged chunk is skipped, or reading
//! stops at a damaged record frame) or a [`RecordReadError`] when nothing usable is left; it
//! never panics. Messages are decoded and reassembled per cycle by their `cycle` field.
//!
//! Memory stays bounded whatever the log's length: the file is read a record or a chunk at a
//! time (positioned reads, no memory map: mapped pages would count in the reader's resident
//! size), never whole. [`LogReader::open`] walks it once for everything but the cycles (channels,
//! metadata, URDF copies, events, the read report with its gaps, the cycle count);
//! [`LogReader::controller_cycles_iter`] and [`LogReader::plant_cycles_iter`] walk it again and
//! hand the cycles over one by one, in cycle order, holding at most a chunk's worth. Only what
//! is not a regular file (a FIFO, a device, a directory) is refused before it is opened: a FIFO
//! would block the open and `/dev/zero` never ends.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::os::unix::fs::{FileExt as _, FileTypeExt as _, OpenOptionsExt as _};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{op, Record};
use mcap::sans_io::{
    LinearReadEvent, LinearReader, LinearReaderOptions, SummaryReadEvent, SummaryReader,
    SummaryReaderOptions,
};

use super::encode::{decode_change, decode_cycle, decode_event};
use super::records::{
    cycle_flags, ChangeRecord, ControllerCycleRecord, EventRecord, PlantCycleRecord,
};
use super::ring::DropCounts;
use super::schema::Channel as _;
use super::schema::{
    change_schema_text, cycle_schema_text, event_schema_text, schema_names, Assembled, CycleRecord,
    LogLayout, Role, MESSAGE_ENCODING, SCHEMA_ENCODING,
};
use super::writer::{
    EVENT_CODES_METADATA_NAME, FINAL_METADATA_NAME, RUN_METADATA_NAME, SEVERITIES_METADATA_NAME,
    URDF_MEDIA_TYPE,
};

/// Largest record (or decompressed chunk) the reader accepts [bytes].
pub const RECORD_LENGTH_LIMIT: usize = 64 << 20;
/// Warnings beyond this many are counted, not stored.
const MAX_WARNINGS: usize = 64;

const MAGIC: &[u8] = mcap::MAGIC;

/// A log could not be read at all.
#[derive(Debug, thiserror::Error)]
pub enum RecordReadError {
    /// The file could not be opened or read.
    #[error("cannot read {path}: {source}")]
    Open {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The path is not a regular file (after following symlinks): a FIFO, a device, a
    /// socket or a directory. Refused before opening it (a FIFO would block the open, a
    /// device like `/dev/zero` never ends).
    #[error("{path} is {kind}, not a regular file: not a log")]
    NotAFile {
        /// The path.
        path: PathBuf,
        /// What it is ("a FIFO (named pipe)", "a character device", ...).
        kind: &'static str,
    },
    /// The file is empty.
    #[error("{path} is empty (0 bytes): not an MCAP log")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// The file does not start with the MCAP magic.
    #[error("{path} is not an MCAP file (bad magic)")]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// An MCAP file, but not a halc log (other topics, schemas or encodings).
    #[error("{path} is not a halc log: {reason}")]
    Foreign {
        /// The file.
        path: PathBuf,
        /// What did not match.
        reason: String,
    },
    /// A halc log too damaged to yield anything (e.g. the channel definitions are lost).
    #[error("{path} is a damaged halc log with nothing readable: {reason}")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// What was damaged.
        reason: String,
    },
    /// Cycles of one role were asked of a log of the other role.
    #[error("{path} is a {found} log, not a {expected} log")]
    WrongRole {
        /// The file.
        path: PathBuf,
        /// The role asked for.
        expected: Role,
        /// The role of the file.
        found: Role,
    },
}

/// How the read went.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReadReport {
    /// The file was finalised (summary section present and used).
    pub complete: bool,
    /// Everything that was missing, damaged or odd, one line each.
    pub warnings: Vec<String>,
    /// Warnings not stored because there were too many.
    pub warnings_suppressed: usize,
    /// Messages decoded.
    pub messages_read: u64,
    /// Chunks read successfully.
    pub chunks_read: u64,
    /// Chunks skipped because they were damaged.
    pub chunks_skipped: u64,
    /// Cycles seen on some but not all per-cycle channels (dropped from the result).
    pub incomplete_cycles: u64,
    /// Missing cycle ranges `(first, last)` inside the recovered range, inclusive (slots the
    /// loop skipped and counted are not missing).
    pub gaps: Vec<(u64, u64)>,
    /// File size [bytes].
    pub bytes: u64,
}

impl ReadReport {
    fn warn(&mut self, w: String) {
        if self.warnings.len() < MAX_WARNINGS {
            self.warnings.push(w);
        } else {
            self.warnings_suppressed += 1;
        }
    }
}

/// The `halc.run` metadata of a log.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RunInfo {
    /// The full resolved config the run used.
    pub config_toml: String,
    /// halc crate version that wrote the log.
    pub crate_version: String,
    /// Git revision, if it was known.
    pub git_revision: Option<String>,
    /// Host name.
    pub host: String,
    /// RT settings obtained (JSON text).
    pub rt_obtained_json: String,
    /// Rotation segment index of this file (0 = first).
    pub segment: u32,
    /// All entries as written (including `extra.*`).
    pub entries: BTreeMap<String, String>,
}

/// The `halc.final` metadata of a finalised log.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FinalInfo {
    /// Records dropped because the ring was full (whole run up to this file's end).
    pub dropped: DropCounts,
    /// Records refused for a wrong layout.
    pub rejected_cycles: u64,
    /// Cycle records written to this file.
    pub cycles_written: u64,
    /// The run summary JSON, if the writer was given one.
    pub summary_json: Option<String>,
    /// This file is the last of its rotation sequence.
    pub last_segment: bool,
    /// Next file of the rotation sequence, if any.
    pub next_file: Option<String>,
}

/// The `halc.event_codes` and `halc.event_severities` metadata: the names of the event codes
/// and severities as the writer knew them.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct EventTables {
    /// Event code -> name (see [`super::EventCode::ALL`]).
    pub codes: BTreeMap<u32, String>,
    /// Severity -> name (see [`super::Severity::ALL`]).
    pub severities: BTreeMap<u8, String>,
}

/// A halc log, opened and checked: its metadata, events and read report in memory, its cycles
/// read on demand ([`LogReader::controller_cycles_iter`], [`LogReader::plant_cycles_iter`]).
#[derive(Clone, Debug)]
pub struct LogReader {
    path: PathBuf,
    source: Source,
    role: Role,
    layout: LogLayout,
    run: Option<RunInfo>,
    final_info: Option<FinalInfo>,
    event_tables: Option<EventTables>,
    urdfs: BTreeMap<PathBuf, Vec<u8>>,
    cycle_count: u64,
    final_command: Option<ControllerCycleRecord>,
    events: Vec<EventRecord>,
    changes: Vec<ChangeRecord>,
    report: ReadReport,
}

impl LogReader {
    /// Opens the log at `path` and reads everything but its cycles (one walk through the file
    /// in bounded memory). What is not a regular file is refused before it is opened.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RecordReadError> {
        let path = path.as_ref();
        let (source, len) = open_regular(path)?;
        Self::read(path, source, len)
    }

    /// Decodes a log held in memory; `path` only names it in messages.
    pub fn from_bytes(path: impl AsRef<Path>, bytes: &[u8]) -> Result<Self, RecordReadError> {
        Self::read(
            path.as_ref(),
            Source::Memory(Arc::from(bytes)),
            bytes.len() as u64,
        )
    }

    fn read(path: &Path, source: Source, len: u64) -> Result<Self, RecordReadError> {
        let mut scan = Scan::start(path.to_path_buf(), source, len, Pass::Index)?;
        while scan.step() {}
        scan.into_log()
    }

    /// The file read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Which process wrote it.
    pub fn role(&self) -> Role {
        self.role
    }

    /// Array sizes of its records.
    pub fn layout(&self) -> LogLayout {
        self.layout
    }

    /// The `halc.run` metadata, if present.
    pub fn run_info(&self) -> Option<&RunInfo> {
        self.run.as_ref()
    }

    /// The resolved config the run used, if the metadata survived.
    pub fn config_toml(&self) -> Option<&str> {
        self.run.as_ref().map(|r| r.config_toml.as_str())
    }

    /// The exact bytes of the URDF files the run's config read, by the absolute path the stored
    /// config names (logs before the copies: empty).
    pub fn embedded_urdfs(&self) -> &BTreeMap<PathBuf, Vec<u8>> {
        &self.urdfs
    }

    /// The `halc.final` metadata (only in finalised files).
    pub fn final_info(&self) -> Option<&FinalInfo> {
        self.final_info.as_ref()
    }

    /// The event code and severity names stored in the log (logs before the tables: `None`).
    pub fn event_tables(&self) -> Option<&EventTables> {
        self.event_tables.as_ref()
    }

    /// Drop counts written at finalisation (`None` for a crashed file).
    pub fn drops(&self) -> Option<DropCounts> {
        self.final_info.as_ref().map(|f| f.dropped)
    }

    /// The run summary JSON written at finalisation, if any.
    pub fn summary_json(&self) -> Option<&str> {
        self.final_info.as_ref()?.summary_json.as_deref()
    }

    /// Complete cycles in the log (controller cycles or plant steps; the final command is not one).
    pub fn cycle_count(&self) -> u64 {
        self.cycle_count
    }

    /// The controller cycles (complete ones only) in cycle order, read from the file as the
    /// iteration goes: memory stays bounded whatever the log's length. An item is an error only
    /// when the file cannot be read again (changed or removed since it was opened), and is the
    /// last one.
    pub fn controller_cycles_iter(
        &self,
    ) -> Result<CycleIter<ControllerCycleRecord>, RecordReadError> {
        if self.role != Role::Controller {
            return Err(self.wrong_role(Role::Controller));
        }
        self.cycles_iter(|a| match a {
            AnyAssembly::Controller(a) => Some(&mut a.ready),
            AnyAssembly::Plant(_) => None,
        })
    }

    /// The plant steps (complete ones only) in sequence order, read as the iteration goes (see
    /// [`Self::controller_cycles_iter`]).
    pub fn plant_cycles_iter(&self) -> Result<CycleIter<PlantCycleRecord>, RecordReadError> {
        if self.role != Role::Plant {
            return Err(self.wrong_role(Role::Plant));
        }
        self.cycles_iter(|a| match a {
            AnyAssembly::Plant(a) => Some(&mut a.ready),
            AnyAssembly::Controller(_) => None,
        })
    }

    fn cycles_iter<R>(&self, ready: ReadyOf<R>) -> Result<CycleIter<R>, RecordReadError> {
        let len = self.report.bytes;
        let scan = Scan::start(self.path.clone(), self.source.clone(), len, Pass::Cycles)?;
        Ok(CycleIter {
            scan,
            ready,
            done: false,
        })
    }

    /// Every controller cycle in memory (about 1.3 kB each): for small logs (tests). The tools
    /// use [`Self::controller_cycles_iter`].
    pub fn controller_cycles(&self) -> Result<Vec<ControllerCycleRecord>, RecordReadError> {
        self.controller_cycles_iter()?.collect()
    }

    /// The controller's final command, the `TORQUE_OFF` sent after the last slot (its
    /// `/controller/torque_command` message; flag `cycle_flags::FINAL_COMMAND`): `None` in a plant log,
    /// a log written before it was recorded, or one cut before the end.
    pub fn final_command(&self) -> Option<&ControllerCycleRecord> {
        self.final_command.as_ref()
    }

    /// Every plant step in memory: for small logs (tests). The tools use
    /// [`Self::plant_cycles_iter`].
    pub fn plant_cycles(&self) -> Result<Vec<PlantCycleRecord>, RecordReadError> {
        self.plant_cycles_iter()?.collect()
    }

    /// The events, in file order.
    pub fn events(&self) -> &[EventRecord] {
        &self.events
    }

    /// The applied parameter changes (`/controller/changes`, one record per key), in file
    /// order; [`crate::change::AppliedChange::from_records`] makes changes of them.
    pub fn changes(&self) -> &[ChangeRecord] {
        &self.changes
    }

    /// How the read went (completeness, warnings, gaps).
    pub fn report(&self) -> &ReadReport {
        &self.report
    }

    fn wrong_role(&self, expected: Role) -> RecordReadError {
        RecordReadError::WrongRole {
            path: self.path.clone(),
            expected,
            found: self.role,
        }
    }
}

/// Where a log's bytes come from: the open file, read piecewise, or a buffer (tests).
#[derive(Clone, Debug)]
enum Source {
    File(Arc<File>),
    Memory(Arc<[u8]>),
}

impl Source {
    /// Fills `buf` from `offset`; a short file is an `UnexpectedEof` error.
    fn read_exact_at(&self, buf: &mut [u8], offset: u64) -> std::io::Result<()> {
        match self {
            Source::File(f) => f.read_exact_at(buf, offset),
            Source::Memory(m) => {
                let part = usize::try_from(offset)
                    .ok()
                    .and_then(|s| Some(s..s.checked_add(buf.len())?))
                    .and_then(|r| m.get(r));
                match part {
                    Some(part) => {
                        buf.copy_from_slice(part);
                        Ok(())
                    }
                    None => Err(std::io::ErrorKind::UnexpectedEof.into()),
                }
            }
        }
    }
}

/// What a path is, for [`RecordReadError::NotAFile`].
fn file_kind(t: std::fs::FileType) -> &'static str {
    if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO (named pipe)"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_socket() {
        "a socket"
    } else {
        "not a regular file"
    }
}

/// Opens `path` if it is a regular file (after following symlinks), with its length. The type
/// is checked before the open (opening a FIFO blocks until a writer comes) and again on the
/// open file (the path may have changed in between; `O_NONBLOCK` keeps that open from
/// blocking, and does nothing to reads of a regular file).
fn open_regular(path: &Path) -> Result<(Source, u64), RecordReadError> {
    let open_err = |source| RecordReadError::Open {
        path: path.to_path_buf(),
        source,
    };
    let not_a_file = |t| RecordReadError::NotAFile {
        path: path.to_path_buf(),
        kind: file_kind(t),
    };
    let meta = std::fs::metadata(path).map_err(open_err)?;
    if !meta.is_file() {
        return Err(not_a_file(meta.file_type()));
    }
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(open_err)?;
    let meta = file.metadata().map_err(open_err)?;
    if !meta.is_file() {
        return Err(not_a_file(meta.file_type()));
    }
    Ok((Source::File(Arc::new(file)), meta.len()))
}

/// `Read + Seek` over a [`Source`] of known length, for the mcap summary reader.
struct SourceCursor<'a> {
    source: &'a Source,
    len: u64,
    pos: u64,
}

impl Read for SourceCursor<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = (self.len.saturating_sub(self.pos)).min(buf.len() as u64) as usize;
        self.source.read_exact_at(&mut buf[..n], self.pos)?;
        self.pos += n as u64;
        Ok(n)
    }
}

impl Seek for SourceCursor<'_> {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        let target = match to {
            SeekFrom::Start(p) => Some(p),
            SeekFrom::End(d) => self.len.checked_add_signed(d),
            SeekFrom::Current(d) => self.pos.checked_add_signed(d),
        };
        self.pos = target.ok_or(std::io::ErrorKind::InvalidInput)?;
        Ok(self.pos)
    }
}

/// Where the cycles of each role wait to be handed over by a [`CycleIter`].
type ReadyOf<R> = fn(&mut AnyAssembly) -> Option<&mut VecDeque<R>>;

/// The cycles of a log in order, read from the file as the iteration goes
/// ([`LogReader::controller_cycles_iter`], [`LogReader::plant_cycles_iter`]). It holds at most
/// one chunk's worth of records (plus a bounded window of cycles still missing a channel).
pub struct CycleIter<R> {
    scan: Scan,
    ready: ReadyOf<R>,
    done: bool,
}

impl<R> Iterator for CycleIter<R> {
    type Item = Result<R, RecordReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let ready = self.scan.assembly.as_mut().and_then(self.ready);
            if let Some(record) = ready.and_then(VecDeque::pop_front) {
                return Some(Ok(record));
            }
            if self.done {
                return None;
            }
            if !self.scan.step() {
                self.done = true;
                if let Some(source) = self.scan.io_error.take() {
                    return Some(Err(RecordReadError::Open {
                        path: self.scan.path.clone(),
                        source,
                    }));
                }
                if let Some(a) = self.scan.assembly.as_mut() {
                    a.release_all();
                }
            }
        }
    }
}

fn read_summary(source: &Source, len: u64) -> mcap::McapResult<Option<mcap::Summary>> {
    let mut cursor = SourceCursor {
        source,
        len,
        pos: 0,
    };
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(len)
            .with_record_length_limit(RECORD_LENGTH_LIMIT),
    );
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(n) => {
                let read = cursor.read(reader.insert(n))?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = cursor.seek(to)?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

/// Footer record: opcode, length, summary_start, summary_offset_start, summary_crc.
const FOOTER_RECORD_LEN: usize = 1 + 8 + 8 + 8 + 4;

fn u64_at(bytes: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(bytes.get(at..at + 8)?.try_into().ok()?))
}

fn u32_at(bytes: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(bytes.get(at..at + 4)?.try_into().ok()?))
}

/// The CRC-32 of `source[start..end]`, read a block at a time.
fn crc_of(source: &Source, start: u64, end: u64) -> std::io::Result<u32> {
    let mut hasher = crc32fast::Hasher::new();
    let mut block = vec![0u8; 1 << 20];
    let mut at = start;
    while at < end {
        let n = (end - at).min(block.len() as u64) as usize;
        source.read_exact_at(&mut block[..n], at)?;
        hasher.update(&block[..n]);
        at += n as u64;
    }
    Ok(hasher.finalize())
}

/// The footer record of a finalised file, read from its end (`len` is at least
/// `2 * MAGIC.len() + FOOTER_RECORD_LEN`): its offset and bytes.
fn read_footer(source: &Source, len: u64) -> std::io::Result<(u64, [u8; FOOTER_RECORD_LEN])> {
    let at = len - (MAGIC.len() + FOOTER_RECORD_LEN) as u64;
    let mut footer = [0u8; FOOTER_RECORD_LEN];
    source.read_exact_at(&mut footer, at)?;
    Ok((at, footer))
}

/// Checks the footer's summary CRC (the mcap crate's summary reader does not): a damaged
/// summary must not be trusted for channel definitions and indexes.
fn check_summary_crc(source: &Source, len: u64) -> Result<(), String> {
    let (at, footer) = read_footer(source, len).map_err(|e| e.to_string())?;
    if footer[0] != op::FOOTER {
        return Err("no footer record before the end magic".into());
    }
    let summary_start = u64_at(&footer, 9).ok_or("short footer")?;
    let saved = u32_at(&footer, 25).ok_or("short footer")?;
    if summary_start == 0 || saved == 0 {
        return Ok(()); // no summary, or no CRC written
    }
    if summary_start < MAGIC.len() as u64 || summary_start > at {
        return Err("summary start outside the file".into());
    }
    let calculated = crc_of(source, summary_start, at + 25).map_err(|e| e.to_string())?;
    if calculated != saved {
        return Err(format!(
            "summary CRC mismatch (saved {saved:08x}, calculated {calculated:08x})"
        ));
    }
    Ok(())
}

/// Checks the data-section CRC of the DataEnd record. Chunks carry their own CRCs; this also
/// covers the metadata records, which have none.
fn check_data_crc(source: &Source, len: u64) -> Result<(), String> {
    let (footer_at, footer) = read_footer(source, len).map_err(|e| e.to_string())?;
    let summary_start = u64_at(&footer, 9).unwrap_or(0);
    let data_end_start = if summary_start == 0 || summary_start > footer_at {
        footer_at
    } else {
        summary_start
    };
    let Some(at) = data_end_start.checked_sub(1 + 8 + 4) else {
        return Err("no data end record".into());
    };
    let mut data_end = [0u8; 1 + 8 + 4];
    if source.read_exact_at(&mut data_end, at).is_err()
        || data_end[0] != op::DATA_END
        || u64_at(&data_end, 1) != Some(4)
    {
        return Err("no data end record before the summary".into());
    }
    let saved = u32_at(&data_end, 9).unwrap_or(0);
    if saved == 0 {
        return Ok(());
    }
    let calculated = crc_of(source, 0, at).map_err(|e| e.to_string())?;
    if calculated != saved {
        return Err(format!(
            "data section CRC mismatch (saved {saved:08x}, calculated {calculated:08x}): the file was modified or damaged; chunks were checked one by one, metadata may be wrong"
        ));
    }
    Ok(())
}

/// A halc channel found in the file.
#[derive(Clone)]
struct ChannelInfo {
    topic: String,
    kind: ChannelKind,
}

/// What a halc channel carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ChannelKind {
    /// The per-cycle channel at this index into `R::CHANNELS`.
    Cycle(usize),
    /// The events.
    Events,
    /// The applied parameter changes (controller logs).
    Changes,
}

/// Cycles still missing a channel that are held back, at most. A writer puts all messages of a
/// cycle next to each other, so a normal log has at most one; a cycle missing a channel (a
/// damaged chunk) holds back the ones after it until this many have gathered, and is then
/// dropped as incomplete.
const PENDING_LIMIT: usize = 1024;

/// Per-role reassembly of cycles from their channel messages, streaming: a cycle is handed on
/// (to `ready`, in cycle order) as soon as it is complete and no earlier one is pending.
struct Assembly<R: CycleRecord> {
    layout: LogLayout,
    pass: Pass,
    pending: BTreeMap<u64, (R, u8)>,
    /// The last cycle handed on or dropped: messages at or before it come too late.
    released: Option<u64>,
    /// The last cycle handed on (for the gaps).
    last_complete: Option<u64>,
    /// Complete cycles, in order, until the iteration takes them (kept in [`Pass::Cycles`] only).
    ready: VecDeque<R>,
    complete: u64,
    incomplete: u64,
    gaps: Vec<(u64, u64)>,
    final_command: Option<Box<R>>,
    events: Vec<EventRecord>,
    changes: Vec<ChangeRecord>,
    duplicates: u64,
}

impl<R: CycleRecord> Assembly<R> {
    fn new(layout: LogLayout, pass: Pass) -> Self {
        Self {
            layout,
            pass,
            pending: BTreeMap::new(),
            released: None,
            last_complete: None,
            ready: VecDeque::new(),
            complete: 0,
            incomplete: 0,
            gaps: Vec::new(),
            final_command: None,
            events: Vec::new(),
            changes: Vec::new(),
            duplicates: 0,
        }
    }

    /// Decodes one message; returns whether it was used.
    fn add(
        &mut self,
        channel: ChannelKind,
        data: &[u8],
        report: &mut ReadReport,
        topic: &str,
    ) -> bool {
        let c = match channel {
            ChannelKind::Cycle(c) => c,
            // The events and changes are read with the rest.
            ChannelKind::Events | ChannelKind::Changes if self.pass == Pass::Cycles => {
                return false
            }
            ChannelKind::Events => {
                return match decode_event(data) {
                    Ok(e) => {
                        self.events.push(e);
                        true
                    }
                    Err(e) => {
                        report.warn(format!("undecodable message on {topic}: {e}"));
                        false
                    }
                }
            }
            ChannelKind::Changes => {
                return match decode_change(data) {
                    Ok(c) => {
                        self.changes.push(c);
                        true
                    }
                    Err(e) => {
                        report.warn(format!("undecodable message on {topic}: {e}"));
                        false
                    }
                }
            }
        };
        let mut scratch = R::blank(self.layout);
        let channel = R::CHANNELS[c];
        if let Err(e) = decode_cycle(&mut scratch, channel, self.layout, data) {
            report.warn(format!("undecodable message on {topic}: {e}"));
            return false;
        }
        let k = scratch.cycle();
        if self.released.is_some_and(|r| k <= r) {
            // A repeat of a cycle already handed on, or a part of one given up.
            self.duplicates += 1;
            return false;
        }
        let entry = self.pending.entry(k).or_insert((R::blank(self.layout), 0));
        if entry.1 & (1 << c) != 0 {
            self.duplicates += 1;
            return false;
        }
        // Decoding into the cycle's record succeeds as it did into `scratch`.
        let ok = decode_cycle(&mut entry.0, channel, self.layout, data).is_ok();
        if ok {
            entry.1 |= 1 << c;
        }
        self.release(false);
        ok
    }

    /// Hands on the complete cycles at the front, and gives up the oldest pending ones beyond
    /// [`PENDING_LIMIT`] (or all pending ones, at the end of the file).
    fn release(&mut self, all: bool) {
        while let Some((_, (rec, mask))) = self.pending.first_key_value() {
            let assembled = rec.assembled(*mask);
            if assembled != Assembled::Cycle && !all && self.pending.len() <= PENDING_LIMIT {
                break;
            }
            let (k, (rec, _)) = self.pending.pop_first().expect("a first entry");
            self.released = Some(k);
            match assembled {
                Assembled::Cycle => self.hand_on(rec),
                Assembled::FinalCommand => self.final_command = Some(Box::new(rec)),
                Assembled::Incomplete => self.incomplete += 1,
            }
        }
    }

    fn hand_on(&mut self, rec: R) {
        if let Some(a) = self.last_complete {
            // Slots the loop skipped (counted in the record after them) are not losses.
            let b = rec.cycle() - rec.skipped_before().min(rec.cycle());
            if b > a + 1 {
                self.gaps.push((a + 1, b - 1));
            }
        }
        self.last_complete = Some(rec.cycle());
        self.complete += 1;
        if self.pass == Pass::Cycles {
            self.ready.push_back(rec);
        }
    }

    /// Ends the read: the last pending cycles, the warnings.
    fn finish(mut self, report: &mut ReadReport) -> AssemblyEnd<R> {
        self.release(true);
        if self.incomplete > 0 {
            report.incomplete_cycles = self.incomplete;
            report.warn(format!(
                "{} cycle(s) missing on some channels were left out",
                self.incomplete
            ));
        }
        if self.duplicates > 0 {
            report.warn(format!(
                "{} duplicate or out-of-order message(s) ignored",
                self.duplicates
            ));
        }
        report.gaps = std::mem::take(&mut self.gaps);
        if !report.gaps.is_empty() {
            let missing: u64 = report.gaps.iter().map(|(a, b)| b - a + 1).sum();
            report.warn(format!(
                "{missing} cycle(s) missing in {} gap(s), the first at cycle {}",
                report.gaps.len(),
                report.gaps[0].0
            ));
        }
        AssemblyEnd {
            cycles: self.complete,
            final_command: self.final_command.map(|r| *r),
            events: self.events,
            changes: self.changes,
        }
    }
}

/// What a finished assembly hands the reader.
struct AssemblyEnd<R> {
    cycles: u64,
    final_command: Option<R>,
    events: Vec<EventRecord>,
    changes: Vec<ChangeRecord>,
}

enum AnyAssembly {
    Controller(Assembly<ControllerCycleRecord>),
    Plant(Assembly<PlantCycleRecord>),
}

impl AnyAssembly {
    fn role(&self) -> Role {
        match self {
            AnyAssembly::Controller(_) => Role::Controller,
            AnyAssembly::Plant(_) => Role::Plant,
        }
    }

    fn layout(&self) -> LogLayout {
        match self {
            AnyAssembly::Controller(a) => a.layout,
            AnyAssembly::Plant(a) => a.layout,
        }
    }

    fn release_all(&mut self) {
        match self {
            AnyAssembly::Controller(a) => a.release(true),
            AnyAssembly::Plant(a) => a.release(true),
        }
    }
}

/// Which walk through the file: [`LogReader::open`]'s (everything but the cycles) or a
/// [`CycleIter`]'s (only the cycles).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Pass {
    Index,
    Cycles,
}

/// Which halc channel a topic is: its role, kind and schema name.
fn halc_topic(topic: &str) -> Option<(Role, ChannelKind, &'static str)> {
    fn find<R: CycleRecord>(topic: &str) -> Option<(Role, ChannelKind, &'static str)> {
        if topic == R::EVENTS_TOPIC {
            return Some((R::ROLE, ChannelKind::Events, schema_names::EVENT));
        }
        if R::CHANGES_TOPIC == Some(topic) {
            return Some((R::ROLE, ChannelKind::Changes, schema_names::CHANGE));
        }
        R::CHANNELS
            .iter()
            .position(|c| c.spec().topic == topic)
            .map(|i| {
                (
                    R::ROLE,
                    ChannelKind::Cycle(i),
                    R::CHANNELS[i].spec().schema_name,
                )
            })
    }
    find::<ControllerCycleRecord>(topic).or_else(|| find::<PlantCycleRecord>(topic))
}

fn expected_schema(role: Role, kind: ChannelKind, layout: LogLayout) -> String {
    match (role, kind) {
        (_, ChannelKind::Events) => event_schema_text(),
        (_, ChannelKind::Changes) => change_schema_text(),
        (Role::Controller, ChannelKind::Cycle(i)) => {
            cycle_schema_text::<ControllerCycleRecord>(ControllerCycleRecord::CHANNELS[i], layout)
        }
        (Role::Plant, ChannelKind::Cycle(i)) => {
            cycle_schema_text::<PlantCycleRecord>(PlantCycleRecord::CHANNELS[i], layout)
        }
    }
}

type SchemaEntry = (String, String, Vec<u8>);

/// How far a walk through the file has come.
enum Walk {
    /// A finished file: its chunks by index, sorted by offset (`(offset, length)`).
    Indexed {
        chunks: Vec<(u64, u64)>,
        next: usize,
    },
    /// An unfinished or crashed file: the top-level record at this offset is next.
    Linear {
        pos: u64,
    },
    Done,
}

/// State of one walk through a log.
struct Scan {
    path: PathBuf,
    source: Source,
    len: u64,
    pass: Pass,
    walk: Walk,
    /// Reused for each record or chunk read.
    buf: Vec<u8>,
    /// The file could not be read (an OS error, or it is shorter than when it was opened).
    io_error: Option<std::io::Error>,
    /// Message counts per channel from the summary's statistics, checked at the end.
    expected_counts: Vec<(u16, u64)>,
    report: ReadReport,
    schemas: HashMap<u16, SchemaEntry>,
    channels: HashMap<u16, ChannelInfo>,
    read_counts: HashMap<u16, u64>,
    foreign_channels: HashMap<u16, String>,
    foreign_reason: Option<String>,
    unknown_channel_messages: u64,
    assembly: Option<AnyAssembly>,
    run: Option<RunInfo>,
    final_info: Option<FinalInfo>,
    event_tables: Option<EventTables>,
    header_library: Option<String>,
    urdfs: BTreeMap<PathBuf, Vec<u8>>,
}

impl Scan {
    /// Checks the magic, reads the header and (for a finished file) the summary, and sets up
    /// the walk through the chunks.
    fn start(path: PathBuf, source: Source, len: u64, pass: Pass) -> Result<Self, RecordReadError> {
        if len == 0 {
            return Err(RecordReadError::Empty { path });
        }
        let mut magic = [0u8; 8];
        if len < MAGIC.len() as u64
            || source.read_exact_at(&mut magic, 0).is_err()
            || magic != MAGIC
        {
            return Err(RecordReadError::NotMcap { path });
        }
        let mut scan = Self {
            path,
            source,
            len,
            pass,
            walk: Walk::Done,
            buf: Vec::new(),
            io_error: None,
            expected_counts: Vec::new(),
            report: ReadReport {
                bytes: len,
                ..Default::default()
            },
            schemas: HashMap::new(),
            channels: HashMap::new(),
            read_counts: HashMap::new(),
            foreign_channels: HashMap::new(),
            foreign_reason: None,
            unknown_channel_messages: 0,
            assembly: None,
            run: None,
            final_info: None,
            event_tables: None,
            header_library: None,
            urdfs: BTreeMap::new(),
        };
        scan.read_header();
        let mut tail = [0u8; 8];
        let finalised = len >= (2 * MAGIC.len() + FOOTER_RECORD_LEN) as u64
            && scan.source.read_exact_at(&mut tail, len - 8).is_ok()
            && tail == MAGIC;
        let summary = if !finalised {
            Err(
                "the file has no footer: the writer did not finish (crash, kill or still running)"
                    .to_string(),
            )
        } else {
            match check_summary_crc(&scan.source, len)
                .and_then(|()| read_summary(&scan.source, len).map_err(|e| e.to_string()))
            {
                Ok(Some(summary)) if !summary.chunk_indexes.is_empty() => Ok(summary),
                Ok(_) => Err("the file has no summary section".to_string()),
                Err(e) => Err(format!("the summary section is unreadable ({e})")),
            }
        };
        match summary {
            Ok(summary) => {
                scan.report.complete = true;
                if pass == Pass::Index {
                    if let Err(w) = check_data_crc(&scan.source, len) {
                        scan.report.warn(w);
                    }
                }
                scan.start_indexed(&summary);
            }
            Err(why) => {
                scan.report.warn(format!("{why}; read linearly"));
                scan.walk = Walk::Linear {
                    pos: MAGIC.len() as u64,
                };
            }
        }
        match scan.io_error.take() {
            Some(source) => Err(RecordReadError::Open {
                path: scan.path,
                source,
            }),
            None => Ok(scan),
        }
    }

    /// Reads `length` bytes at `offset` into `self.buf` (the caller checked the range);
    /// `false` (and `io_error` set) when the file cannot be read.
    fn read_into_buf(&mut self, offset: u64, length: u64) -> bool {
        self.buf.clear();
        self.buf.resize(length as usize, 0);
        match self.source.read_exact_at(&mut self.buf, offset) {
            Ok(()) => true,
            Err(e) => {
                self.io_error.get_or_insert(e);
                false
            }
        }
    }

    /// `offset..offset+length` lies inside the file, after the magic, and is not longer than
    /// a record may be.
    fn in_file(&self, offset: u64, length: u64) -> bool {
        offset >= MAGIC.len() as u64
            && length <= RECORD_LENGTH_LIMIT as u64 + 9
            && offset
                .checked_add(length)
                .is_some_and(|end| end <= self.len)
    }

    /// Walks one chunk (or top-level record); `false` at the end of the walk, or when the file
    /// cannot be read (`io_error`).
    fn step(&mut self) -> bool {
        if self.io_error.is_some() {
            return false;
        }
        match &mut self.walk {
            Walk::Indexed { chunks, next } => {
                let Some(&(offset, length)) = chunks.get(*next) else {
                    self.walk = Walk::Done;
                    self.end_indexed();
                    return false;
                };
                *next += 1;
                self.indexed_chunk(offset, length);
                true
            }
            Walk::Linear { pos } => {
                let pos = *pos;
                match self.linear_record(pos) {
                    Some(next) => {
                        self.walk = Walk::Linear { pos: next };
                        true
                    }
                    None => {
                        self.walk = Walk::Done;
                        false
                    }
                }
            }
            Walk::Done => false,
        }
    }

    /// Reads the header record right after the start magic (who wrote the file).
    fn read_header(&mut self) {
        let at = MAGIC.len() as u64;
        let mut frame = [0u8; 9];
        if self.source.read_exact_at(&mut frame, at).is_err() || frame[0] != op::HEADER {
            return;
        }
        let Some(len) = u64_at(&frame, 1) else {
            return;
        };
        if !self.in_file(at + 9, len) || !self.read_into_buf(at + 9, len) {
            self.io_error = None; // a short header is damage, reported by the walk
            return;
        }
        if let Ok(Record::Header(h)) = mcap::parse_record(op::HEADER, &self.buf) {
            self.header_library = Some(h.library);
        }
    }

    /// Finished file: schemas and channels from the summary, metadata and URDF copies by
    /// index ([`Pass::Index`] only); the chunks are walked by [`Self::step`].
    fn start_indexed(&mut self, summary: &mcap::Summary) {
        let mut ids: Vec<_> = summary.channels.keys().copied().collect();
        ids.sort_unstable();
        for id in ids {
            let ch = &summary.channels[&id];
            let schema = match &ch.schema {
                Some(s) => (s.name.clone(), s.encoding.clone(), s.data.to_vec()),
                None => Default::default(),
            };
            self.add_channel(id, &ch.topic, &ch.message_encoding, &ch.metadata, &schema);
        }
        if self.pass == Pass::Index {
            for index in &summary.metadata_indexes {
                let read = self
                    .read_indexed_record(index.offset, index.length)
                    .and_then(|buf| {
                        let at_start = mcap::records::MetadataIndex {
                            offset: 0,
                            ..index.clone()
                        };
                        mcap::read::metadata(buf, &at_start)
                    });
                match read {
                    Ok(m) => self.add_metadata(m),
                    Err(e) => self
                        .report
                        .warn(format!("metadata record `{}` unreadable: {e}", index.name)),
                }
            }
            for index in &summary.attachment_indexes {
                if index.media_type != URDF_MEDIA_TYPE {
                    continue;
                }
                let read = self
                    .read_indexed_record(index.offset, index.length)
                    .and_then(|buf| {
                        let at_start = mcap::records::AttachmentIndex {
                            offset: 0,
                            ..index.clone()
                        };
                        mcap::read::attachment(buf, &at_start)
                            .map(|a| (a.name, a.media_type, a.data.into_owned()))
                    });
                match read {
                    Ok((name, media_type, data)) => self.add_attachment(&name, &media_type, &data),
                    Err(e) => self
                        .report
                        .warn(format!("attachment `{}` unreadable: {e}", index.name)),
                }
            }
            if let Some(stats) = &summary.stats {
                self.expected_counts = stats
                    .channel_message_counts
                    .iter()
                    .map(|(&id, &n)| (id, n))
                    .collect();
            }
        }
        let mut chunks: Vec<_> = summary
            .chunk_indexes
            .iter()
            .map(|c| (c.chunk_start_offset, c.chunk_length))
            .collect();
        chunks.sort_unstable();
        self.walk = Walk::Indexed { chunks, next: 0 };
    }

    /// The record an index points at, in `self.buf`.
    fn read_indexed_record(&mut self, offset: u64, length: u64) -> mcap::McapResult<&[u8]> {
        if !self.in_file(offset, length) {
            return Err(mcap::McapError::BadIndex);
        }
        if !self.read_into_buf(offset, length) {
            return Err(mcap::McapError::BadIndex);
        }
        Ok(&self.buf)
    }

    fn indexed_chunk(&mut self, offset: u64, length: u64) {
        if !self.in_file(offset, length) {
            self.report.chunks_skipped += 1;
            self.report.warn(format!(
                "chunk index points outside the file (byte {offset}); chunk skipped"
            ));
            return;
        }
        if self.read_into_buf(offset, length) {
            let buf = std::mem::take(&mut self.buf);
            self.read_chunk(&buf, offset);
            self.buf = buf;
        }
    }

    /// The end of an indexed walk: the summary's message counts against those read.
    fn end_indexed(&mut self) {
        for (id, expected) in std::mem::take(&mut self.expected_counts) {
            let Some(info) = self.channels.get(&id) else {
                continue;
            };
            let got = self.read_counts.get(&id).copied().unwrap_or(0);
            if got != expected {
                let topic = info.topic.clone();
                self.report.warn(format!(
                    "{topic}: the summary counts {expected} messages, {got} were readable"
                ));
            }
        }
    }

    /// Unfinished or crashed file: reads the top-level record at `pos`; the offset of the next
    /// one, or `None` at the end (or where the file is damaged beyond reading on).
    fn linear_record(&mut self, pos: u64) -> Option<u64> {
        let len = self.len;
        if pos == len {
            self.report.warn(format!(
                "file ends at byte {len} without a footer (the writer did not finish)"
            ));
            return None;
        }
        if len - pos < 9 {
            self.report.warn(format!(
                "file truncated inside a record header at byte {pos} of {len}"
            ));
            return None;
        }
        let mut frame = [0u8; 9];
        if let Err(e) = self.source.read_exact_at(&mut frame, pos) {
            self.io_error.get_or_insert(e);
            return None;
        }
        let opcode = frame[0];
        let rec_len = u64_at(&frame, 1).expect("9 bytes");
        if rec_len > (len - pos - 9) || rec_len > RECORD_LENGTH_LIMIT as u64 {
            self.report.warn(format!(
                "truncated or damaged record (opcode 0x{opcode:02x}, length {rec_len}) at byte {pos} of {len}; the rest of the file is lost"
            ));
            return None;
        }
        let end = pos + 9 + rec_len;
        match opcode {
            op::CHUNK => {
                if !self.read_into_buf(pos, 9 + rec_len) {
                    return None;
                }
                let buf = std::mem::take(&mut self.buf);
                self.read_chunk(&buf, pos);
                self.buf = buf;
            }
            op::HEADER | op::METADATA | op::SCHEMA | op::CHANNEL | op::MESSAGE | op::ATTACHMENT => {
                if !self.read_into_buf(pos + 9, rec_len) {
                    return None;
                }
                let buf = std::mem::take(&mut self.buf);
                match mcap::parse_record(opcode, &buf) {
                    Ok(r) => self.handle_record(r),
                    Err(e) => self.report.warn(format!(
                        "record (opcode 0x{opcode:02x}) at byte {pos} unreadable: {e}"
                    )),
                }
                self.buf = buf;
            }
            op::DATA_END | op::FOOTER => return None,
            _ => {} // message indexes, statistics, ... are not needed
        }
        Some(end)
    }

    /// CRC-checks and reads one chunk record (`record` includes opcode and length).
    fn read_chunk(&mut self, record: &[u8], offset: u64) {
        if record.first() != Some(&op::CHUNK) {
            self.report.chunks_skipped += 1;
            self.report.warn(format!(
                "no chunk record at byte {offset} (damaged); skipped"
            ));
            return;
        }
        let mut reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_skip_start_magic(true)
                .with_skip_end_magic(true)
                .with_prevalidate_chunk_crcs(true)
                .with_record_length_limit(RECORD_LENGTH_LIMIT),
        );
        let mut remaining = record;
        let mut records = 0u64;
        let mut failure = None;
        while let Some(event) = reader.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(n)) => {
                    let take = n.min(remaining.len());
                    reader.insert(take).copy_from_slice(&remaining[..take]);
                    reader.notify_read(take);
                    remaining = &remaining[take..];
                }
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    match mcap::parse_record(opcode, data) {
                        Ok(rec) => {
                            records += 1;
                            self.handle_record(rec);
                        }
                        Err(e) => {
                            failure = Some(e);
                            break;
                        }
                    }
                }
                Err(e) => {
                    failure = Some(e);
                    break;
                }
            }
        }
        match failure {
            None => self.report.chunks_read += 1,
            Some(e) => {
                self.report.chunks_skipped += 1;
                if records == 0 {
                    self.report
                        .warn(format!("damaged chunk at byte {offset} skipped: {e}"));
                } else {
                    self.report.warn(format!(
                        "chunk at byte {offset} damaged after {records} records: {e}"
                    ));
                }
            }
        }
    }

    fn handle_record(&mut self, rec: Record<'_>) {
        match rec {
            Record::Header(h) => {
                self.header_library.get_or_insert(h.library);
            }
            Record::Schema { header, data } => {
                self.schemas.entry(header.id).or_insert((
                    header.name,
                    header.encoding,
                    data.into_owned(),
                ));
            }
            Record::Channel(ch) => {
                if self.channels.contains_key(&ch.id) || self.foreign_channels.contains_key(&ch.id)
                {
                    return;
                }
                let schema = self.schemas.get(&ch.schema_id).cloned().unwrap_or_default();
                self.add_channel(
                    ch.id,
                    &ch.topic,
                    &ch.message_encoding,
                    &ch.metadata,
                    &schema,
                );
            }
            Record::Message { header, data } => self.add_message(header.channel_id, &data),
            Record::Metadata(m) if self.pass == Pass::Index => self.add_metadata(m),
            Record::Attachment { header, data, .. } if self.pass == Pass::Index => {
                self.add_attachment(&header.name, &header.media_type, &data)
            }
            _ => {}
        }
    }

    /// Keeps a URDF copy (the first of each name: every rotation segment repeats them).
    fn add_attachment(&mut self, name: &str, media_type: &str, data: &[u8]) {
        if media_type == URDF_MEDIA_TYPE {
            self.urdfs
                .entry(PathBuf::from(name))
                .or_insert_with(|| data.to_vec());
        }
    }

    fn add_channel(
        &mut self,
        id: u16,
        topic: &str,
        message_encoding: &str,
        metadata: &BTreeMap<String, String>,
        schema: &SchemaEntry,
    ) {
        let Some((role, kind, schema_name)) = halc_topic(topic) else {
            self.foreign_channels.insert(id, topic.to_string());
            return;
        };
        let (sname, senc, sdata) = schema;
        let layout = metadata
            .get("dof")
            .zip(metadata.get("n_params"))
            .and_then(|(d, p)| LogLayout::new(d.parse().ok()?, p.parse().ok()?));
        let problem = if message_encoding != MESSAGE_ENCODING || senc != SCHEMA_ENCODING {
            Some(format!(
                "{topic} uses message encoding `{message_encoding}` / schema encoding `{senc}`, expected `{MESSAGE_ENCODING}` / `{SCHEMA_ENCODING}`"
            ))
        } else if sname != schema_name {
            Some(format!(
                "{topic} has schema `{sname}`, expected `{schema_name}`"
            ))
        } else if let Some(layout) = layout {
            if sdata[..] != *expected_schema(role, kind, layout).as_bytes() {
                Some(format!(
                    "{topic}: schema text differs from this halc version's for dof={} n_params={}",
                    layout.dof, layout.n_params
                ))
            } else {
                None
            }
        } else {
            Some(format!(
                "{topic} has no valid dof / n_params channel metadata"
            ))
        };
        if let Some(p) = problem {
            self.foreign_reason.get_or_insert(p);
            self.foreign_channels.insert(id, topic.to_string());
            return;
        }
        let layout = layout.expect("checked above");
        match &self.assembly {
            None => {
                self.assembly = Some(match role {
                    Role::Controller => AnyAssembly::Controller(Assembly::new(layout, self.pass)),
                    Role::Plant => AnyAssembly::Plant(Assembly::new(layout, self.pass)),
                });
            }
            Some(a) if a.role() != role || a.layout() != layout => {
                self.foreign_reason.get_or_insert(format!(
                    "{topic} ({role}, dof={}) does not match the log's other channels ({}, dof={})",
                    layout.dof,
                    a.role(),
                    a.layout().dof
                ));
                self.foreign_channels.insert(id, topic.to_string());
                return;
            }
            Some(_) => {}
        }
        self.channels.insert(
            id,
            ChannelInfo {
                topic: topic.to_string(),
                kind,
            },
        );
    }

    fn add_message(&mut self, channel_id: u16, data: &[u8]) {
        let Some(info) = self.channels.get(&channel_id) else {
            if !self.foreign_channels.contains_key(&channel_id) {
                self.unknown_channel_messages += 1;
            }
            return;
        };
        let used = match self.assembly.as_mut() {
            Some(AnyAssembly::Controller(a)) => {
                a.add(info.kind, data, &mut self.report, &info.topic)
            }
            Some(AnyAssembly::Plant(a)) => a.add(info.kind, data, &mut self.report, &info.topic),
            None => false,
        };
        if used {
            self.report.messages_read += 1;
            *self.read_counts.entry(channel_id).or_insert(0) += 1;
        }
    }

    fn add_metadata(&mut self, m: mcap::records::Metadata) {
        let get = |k: &str| m.metadata.get(k).cloned();
        let num = |k: &str| get(k).and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
        if m.name == RUN_METADATA_NAME {
            self.run.get_or_insert(RunInfo {
                config_toml: get("config_toml").unwrap_or_default(),
                crate_version: get("crate_version").unwrap_or_default(),
                git_revision: get("git_revision"),
                host: get("host").unwrap_or_default(),
                rt_obtained_json: get("rt_obtained_json").unwrap_or_default(),
                segment: num("segment") as u32,
                entries: m.metadata.clone(),
            });
        } else if m.name == EVENT_CODES_METADATA_NAME {
            let tables = self.event_tables.get_or_insert_with(EventTables::default);
            for (name, code) in &m.metadata {
                if let Ok(code) = code.parse() {
                    tables.codes.insert(code, name.clone());
                }
            }
        } else if m.name == SEVERITIES_METADATA_NAME {
            let tables = self.event_tables.get_or_insert_with(EventTables::default);
            for (name, code) in &m.metadata {
                if let Ok(code) = code.parse() {
                    tables.severities.insert(code, name.clone());
                }
            }
        } else if m.name == FINAL_METADATA_NAME {
            self.final_info = Some(FinalInfo {
                dropped: DropCounts {
                    cycles: num("dropped_cycles"),
                    events: num("dropped_events"),
                },
                rejected_cycles: num("rejected_cycles"),
                cycles_written: num("cycles_written"),
                summary_json: get("summary_json"),
                last_segment: get("last_segment").as_deref() == Some("true"),
                next_file: get("next_file"),
            });
        }
    }

    fn into_log(mut self) -> Result<LogReader, RecordReadError> {
        if let Some(source) = self.io_error.take() {
            return Err(RecordReadError::Open {
                path: self.path,
                source,
            });
        }
        if let Some(reason) = self.foreign_reason.take() {
            return Err(RecordReadError::Foreign {
                path: self.path,
                reason,
            });
        }
        let Some(assembly) = self.assembly.take() else {
            let maybe_halc = match &self.header_library {
                Some(lib) => lib.starts_with("halc"),
                None => true, // header unreadable: cannot tell, assume damage
            };
            if self.run.is_some() || (self.foreign_channels.is_empty() && maybe_halc) {
                let mut reason = "no channel definitions could be read".to_string();
                if let Some(w) = self.report.warnings.last() {
                    reason = format!("{reason} ({w})");
                }
                return Err(RecordReadError::Unreadable {
                    path: self.path,
                    reason,
                });
            }
            let mut topics: Vec<_> = self.foreign_channels.values().cloned().collect();
            topics.sort();
            topics.dedup();
            let library = self.header_library.unwrap_or_default();
            return Err(RecordReadError::Foreign {
                path: self.path,
                reason: format!(
                    "no halc channels (written by `{library}`; topics: {})",
                    topics.join(", ")
                ),
            });
        };
        if self.unknown_channel_messages > 0 {
            self.report.warn(format!(
                "{} message(s) on undefined channels ignored",
                self.unknown_channel_messages
            ));
        }
        if self.run.is_none() {
            self.report
                .warn("the run metadata (config, versions) is missing".into());
        }
        if self.report.complete && self.final_info.is_none() {
            self.report
                .warn("the final metadata (drop counts, summary) is missing".into());
        }
        let role = assembly.role();
        let layout = assembly.layout();
        let (cycle_count, final_command, events, changes) = match assembly {
            AnyAssembly::Controller(a) => {
                let end = a.finish(&mut self.report);
                let last = end.final_command.map(|mut r| {
                    r.flags |= cycle_flags::FINAL_COMMAND;
                    r
                });
                (end.cycles, last, end.events, end.changes)
            }
            AnyAssembly::Plant(a) => {
                let end = a.finish(&mut self.report);
                (end.cycles, None, end.events, end.changes)
            }
        };
        Ok(LogReader {
            path: self.path,
            source: self.source,
            role,
            layout,
            run: self.run,
            final_info: self.final_info,
            event_tables: self.event_tables,
            urdfs: self.urdfs,
            cycle_count,
            final_command,
            events,
            changes,
            report: self.report,
        })
    }
}
