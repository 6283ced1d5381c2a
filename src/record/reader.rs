//! The one log reader (used by replay, report, plot and the tests). It reads a finished file
//! through its summary section (chunk indexes, metadata indexes) and an unfinished or crashed
//! file linearly. Either way every chunk is CRC-checked before any of its records is used, and
//! every record length is bounded by the file size and [`RECORD_LENGTH_LIMIT`]. Truncation and
//! corruption become warnings in the [`ReadReport`] (the damaged chunk is skipped, or reading
//! stops at a damaged record frame) or a [`RecordReadError`] when nothing usable is left; it
//! never panics. Messages are decoded and reassembled per cycle by their `cycle` field.

use std::collections::{BTreeMap, HashMap};
use std::io::{Read, Seek};
use std::path::{Path, PathBuf};

use mcap::records::{op, Record};
use mcap::sans_io::{
    LinearReadEvent, LinearReader, LinearReaderOptions, SummaryReadEvent, SummaryReader,
    SummaryReaderOptions,
};

use super::encode::{decode_cycle, decode_event};
use super::records::{cycle_flags, ControllerCycleRecord, EventRecord, PlantCycleRecord};
use super::ring::DropCounts;
use super::schema::Channel as _;
use super::schema::{
    cycle_schema_text, event_schema_text, schema_names, Assembled, CycleRecord, LogLayout, Role,
    MESSAGE_ENCODING, SCHEMA_ENCODING,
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

/// Cycles of either role.
#[derive(Clone, Debug, PartialEq)]
pub enum LogCycles {
    /// Controller cycles, sorted by cycle.
    Controller(Vec<ControllerCycleRecord>),
    /// Plant steps, sorted by sequence number.
    Plant(Vec<PlantCycleRecord>),
}

/// A decoded halc log.
#[derive(Clone, Debug)]
pub struct LogReader {
    path: PathBuf,
    role: Role,
    layout: LogLayout,
    run: Option<RunInfo>,
    final_info: Option<FinalInfo>,
    event_tables: Option<EventTables>,
    urdfs: BTreeMap<PathBuf, Vec<u8>>,
    cycles: LogCycles,
    final_command: Option<ControllerCycleRecord>,
    events: Vec<EventRecord>,
    report: ReadReport,
}

impl LogReader {
    /// Reads and decodes the log at `path`.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, RecordReadError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| RecordReadError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(path, &bytes)
    }

    /// Decodes a log held in memory; `path` only names it in messages.
    pub fn from_bytes(path: impl AsRef<Path>, bytes: &[u8]) -> Result<Self, RecordReadError> {
        let path = path.as_ref().to_path_buf();
        if bytes.is_empty() {
            return Err(RecordReadError::Empty { path });
        }
        if !bytes.starts_with(MAGIC) {
            return Err(RecordReadError::NotMcap { path });
        }
        let mut scan = Scan::new(path.clone(), bytes.len() as u64);
        scan.read_header(bytes);
        let finalised =
            bytes.len() >= 2 * MAGIC.len() + FOOTER_RECORD_LEN && bytes.ends_with(MAGIC);
        let summary = if !finalised {
            Err(
                "the file has no footer: the writer did not finish (crash, kill or still running)"
                    .to_string(),
            )
        } else {
            match check_summary_crc(bytes)
                .and_then(|()| read_summary(bytes).map_err(|e| e.to_string()))
            {
                Ok(Some(summary)) if !summary.chunk_indexes.is_empty() => Ok(summary),
                Ok(_) => Err("the file has no summary section".to_string()),
                Err(e) => Err(format!("the summary section is unreadable ({e})")),
            }
        };
        match summary {
            Ok(summary) => {
                scan.report.complete = true;
                if let Err(w) = check_data_crc(bytes) {
                    scan.report.warn(w);
                }
                scan.read_indexed(bytes, &summary);
            }
            Err(why) => {
                scan.report.warn(format!("{why}; read linearly"));
                scan.read_linear(bytes);
            }
        }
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

    /// All complete cycles, of either role.
    pub fn cycles(&self) -> &LogCycles {
        &self.cycles
    }

    /// The controller cycles (sorted, complete ones only).
    pub fn controller_cycles(&self) -> Result<&[ControllerCycleRecord], RecordReadError> {
        match &self.cycles {
            LogCycles::Controller(c) => Ok(c),
            LogCycles::Plant(_) => Err(self.wrong_role(Role::Controller)),
        }
    }

    /// The controller's final command, the `TORQUE_OFF` sent after the last slot (its
    /// `/controller/torque_command` message; flag `cycle_flags::FINAL_COMMAND`): `None` in a plant log,
    /// a log written before it was recorded, or one cut before the end.
    pub fn final_command(&self) -> Option<&ControllerCycleRecord> {
        self.final_command.as_ref()
    }

    /// The plant steps (sorted, complete ones only).
    pub fn plant_cycles(&self) -> Result<&[PlantCycleRecord], RecordReadError> {
        match &self.cycles {
            LogCycles::Plant(c) => Ok(c),
            LogCycles::Controller(_) => Err(self.wrong_role(Role::Plant)),
        }
    }

    /// The events, in file order.
    pub fn events(&self) -> &[EventRecord] {
        &self.events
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

fn read_summary(bytes: &[u8]) -> mcap::McapResult<Option<mcap::Summary>> {
    let mut cursor = std::io::Cursor::new(bytes);
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(bytes.len() as u64)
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

/// Checks the footer's summary CRC (the mcap crate's summary reader does not): a damaged
/// summary must not be trusted for channel definitions and indexes.
fn check_summary_crc(bytes: &[u8]) -> Result<(), String> {
    let footer = bytes.len() - MAGIC.len() - FOOTER_RECORD_LEN;
    if bytes[footer] != op::FOOTER {
        return Err("no footer record before the end magic".into());
    }
    let summary_start = u64_at(bytes, footer + 9).ok_or("short footer")?;
    let saved = u32_at(bytes, footer + 25).ok_or("short footer")?;
    if summary_start == 0 || saved == 0 {
        return Ok(()); // no summary, or no CRC written
    }
    let start = usize::try_from(summary_start)
        .ok()
        .filter(|&s| s >= MAGIC.len() && s <= footer)
        .ok_or("summary start outside the file")?;
    let calculated = crc32fast::hash(&bytes[start..footer + 25]);
    if calculated != saved {
        return Err(format!(
            "summary CRC mismatch (saved {saved:08x}, calculated {calculated:08x})"
        ));
    }
    Ok(())
}

/// Checks the data-section CRC of the DataEnd record. Chunks carry their own CRCs; this also
/// covers the metadata records, which have none.
fn check_data_crc(bytes: &[u8]) -> Result<(), String> {
    let footer = bytes.len() - MAGIC.len() - FOOTER_RECORD_LEN;
    let summary_start = u64_at(bytes, footer + 9).unwrap_or(0) as usize;
    let data_end_start = if summary_start == 0 {
        footer
    } else {
        summary_start
    };
    let Some(at) = data_end_start.checked_sub(1 + 8 + 4) else {
        return Err("no data end record".into());
    };
    if bytes.get(at) != Some(&op::DATA_END) || u64_at(bytes, at + 1) != Some(4) {
        return Err("no data end record before the summary".into());
    }
    let saved = u32_at(bytes, at + 9).unwrap_or(0);
    if saved == 0 {
        return Ok(());
    }
    let calculated = crc32fast::hash(&bytes[..at]);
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
    /// Index into `R::CHANNELS`, or `None` for the events channel.
    index: Option<usize>,
}

/// Per-role reassembly of cycles from their channel messages.
struct Assembly<R: CycleRecord> {
    layout: LogLayout,
    cycles: BTreeMap<u64, (R, u8)>,
    events: Vec<EventRecord>,
    duplicates: u64,
}

impl<R: CycleRecord> Assembly<R> {
    fn new(layout: LogLayout) -> Self {
        Self {
            layout,
            cycles: BTreeMap::new(),
            events: Vec::new(),
            duplicates: 0,
        }
    }

    /// Decodes one message; returns whether it was used.
    fn add(
        &mut self,
        channel: Option<usize>,
        data: &[u8],
        report: &mut ReadReport,
        topic: &str,
    ) -> bool {
        let Some(c) = channel else {
            return match decode_event(data) {
                Ok(e) => {
                    self.events.push(e);
                    true
                }
                Err(e) => {
                    report.warn(format!("undecodable message on {topic}: {e}"));
                    false
                }
            };
        };
        let mut scratch = R::blank(self.layout);
        let channel = R::CHANNELS[c];
        if let Err(e) = decode_cycle(&mut scratch, channel, self.layout, data) {
            report.warn(format!("undecodable message on {topic}: {e}"));
            return false;
        }
        let entry = self
            .cycles
            .entry(scratch.cycle())
            .or_insert((R::blank(self.layout), 0));
        if entry.1 & (1 << c) != 0 {
            self.duplicates += 1;
            return false;
        }
        // Decoding into the cycle's record succeeds as it did into `scratch`.
        let ok = decode_cycle(&mut entry.0, channel, self.layout, data).is_ok();
        if ok {
            entry.1 |= 1 << c;
        }
        ok
    }

    fn finish(self, report: &mut ReadReport) -> (Vec<R>, Option<R>, Vec<EventRecord>) {
        let mut out = Vec::with_capacity(self.cycles.len());
        let mut final_command = None;
        let mut incomplete = 0u64;
        for (_, (rec, mask)) in self.cycles {
            match rec.assembled(mask) {
                Assembled::Cycle => out.push(rec),
                Assembled::FinalCommand => final_command = Some(rec),
                Assembled::Incomplete => incomplete += 1,
            }
        }
        if incomplete > 0 {
            report.incomplete_cycles = incomplete;
            report.warn(format!(
                "{incomplete} cycle(s) missing on some channels were left out"
            ));
        }
        if self.duplicates > 0 {
            report.warn(format!("{} duplicate message(s) ignored", self.duplicates));
        }
        for w in out.windows(2) {
            // Slots the loop skipped (counted in the record after them) are not losses.
            let (a, b) = (
                w[0].cycle(),
                w[1].cycle() - w[1].skipped_before().min(w[1].cycle()),
            );
            if b > a + 1 {
                report.gaps.push((a + 1, b - 1));
            }
        }
        if !report.gaps.is_empty() {
            let missing: u64 = report.gaps.iter().map(|(a, b)| b - a + 1).sum();
            report.warn(format!(
                "{missing} cycle(s) missing in {} gap(s), the first at cycle {}",
                report.gaps.len(),
                report.gaps[0].0
            ));
        }
        (out, final_command, self.events)
    }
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
}

/// Which halc channel a topic is: role and per-cycle channel index (`None` = events).
fn halc_topic(topic: &str) -> Option<(Role, Option<usize>, &'static str)> {
    fn find<R: CycleRecord>(topic: &str) -> Option<(Role, Option<usize>, &'static str)> {
        if topic == R::EVENTS_TOPIC {
            return Some((R::ROLE, None, schema_names::EVENT));
        }
        R::CHANNELS
            .iter()
            .position(|c| c.spec().topic == topic)
            .map(|i| (R::ROLE, Some(i), R::CHANNELS[i].spec().schema_name))
    }
    find::<ControllerCycleRecord>(topic).or_else(|| find::<PlantCycleRecord>(topic))
}

fn expected_schema(role: Role, index: Option<usize>, layout: LogLayout) -> String {
    match (role, index) {
        (_, None) => event_schema_text(),
        (Role::Controller, Some(i)) => {
            cycle_schema_text::<ControllerCycleRecord>(ControllerCycleRecord::CHANNELS[i], layout)
        }
        (Role::Plant, Some(i)) => {
            cycle_schema_text::<PlantCycleRecord>(PlantCycleRecord::CHANNELS[i], layout)
        }
    }
}

/// `offset..offset+length` if it lies inside `bytes`.
fn checked_range(bytes: &[u8], offset: u64, length: u64) -> Option<std::ops::Range<usize>> {
    let end = offset.checked_add(length)?;
    (end <= bytes.len() as u64 && offset >= MAGIC.len() as u64)
        .then_some(offset as usize..end as usize)
}

type SchemaEntry = (String, String, Vec<u8>);

/// State of one read.
struct Scan {
    path: PathBuf,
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
    fn new(path: PathBuf, bytes: u64) -> Self {
        Self {
            path,
            report: ReadReport {
                bytes,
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
        }
    }

    /// Reads the header record right after the start magic (who wrote the file).
    fn read_header(&mut self, bytes: &[u8]) {
        let at = MAGIC.len();
        if bytes.get(at) != Some(&op::HEADER) {
            return;
        }
        let Some(len) = u64_at(bytes, at + 1).and_then(|l| usize::try_from(l).ok()) else {
            return;
        };
        let Some(body) = (at + 9)
            .checked_add(len)
            .and_then(|end| bytes.get(at + 9..end))
        else {
            return;
        };
        if let Ok(Record::Header(h)) = mcap::parse_record(op::HEADER, body) {
            self.header_library = Some(h.library);
        }
    }

    /// Finished file: schemas and channels from the summary, chunks and metadata by index.
    fn read_indexed(&mut self, bytes: &[u8], summary: &mcap::Summary) {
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
        for index in &summary.metadata_indexes {
            let read = checked_range(bytes, index.offset, index.length)
                .ok_or(mcap::McapError::BadIndex)
                .and_then(|_| mcap::read::metadata(bytes, index));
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
            let read = checked_range(bytes, index.offset, index.length)
                .ok_or(mcap::McapError::BadIndex)
                .and_then(|_| mcap::read::attachment(bytes, index));
            match read {
                Ok(a) => self.add_attachment(&a.name, &a.media_type, &a.data),
                Err(e) => self
                    .report
                    .warn(format!("attachment `{}` unreadable: {e}", index.name)),
            }
        }
        let mut chunks: Vec<_> = summary.chunk_indexes.iter().collect();
        chunks.sort_by_key(|c| c.chunk_start_offset);
        for index in chunks {
            match checked_range(bytes, index.chunk_start_offset, index.chunk_length) {
                Some(range) => self.read_chunk(&bytes[range], index.chunk_start_offset),
                None => {
                    self.report.chunks_skipped += 1;
                    self.report.warn(format!(
                        "chunk index points outside the file (byte {}); chunk skipped",
                        index.chunk_start_offset
                    ));
                }
            }
        }
        if let Some(stats) = &summary.stats {
            for (id, expected) in &stats.channel_message_counts {
                let Some(info) = self.channels.get(id) else {
                    continue;
                };
                let got = self.read_counts.get(id).copied().unwrap_or(0);
                if got != *expected {
                    let topic = info.topic.clone();
                    self.report.warn(format!(
                        "{topic}: the summary counts {expected} messages, {got} were readable"
                    ));
                }
            }
        }
    }

    /// Unfinished or crashed file: walk the top-level records from the start.
    fn read_linear(&mut self, bytes: &[u8]) {
        let len = bytes.len() as u64;
        let mut pos = MAGIC.len() as u64;
        loop {
            if pos == len {
                self.report.warn(format!(
                    "file ends at byte {len} without a footer (the writer did not finish)"
                ));
                break;
            }
            if len - pos < 9 {
                self.report.warn(format!(
                    "file truncated inside a record header at byte {pos} of {len}"
                ));
                break;
            }
            let at = pos as usize;
            let opcode = bytes[at];
            let mut len_bytes = [0u8; 8];
            len_bytes.copy_from_slice(&bytes[at + 1..at + 9]);
            let rec_len = u64::from_le_bytes(len_bytes);
            if rec_len > (len - pos - 9) || rec_len > RECORD_LENGTH_LIMIT as u64 {
                self.report.warn(format!(
                    "truncated or damaged record (opcode 0x{opcode:02x}, length {rec_len}) at byte {pos} of {len}; the rest of the file is lost"
                ));
                break;
            }
            let end = at + 9 + rec_len as usize;
            let body = &bytes[at + 9..end];
            match opcode {
                op::CHUNK => self.read_chunk(&bytes[at..end], pos),
                op::HEADER
                | op::METADATA
                | op::SCHEMA
                | op::CHANNEL
                | op::MESSAGE
                | op::ATTACHMENT => match mcap::parse_record(opcode, body) {
                    Ok(r) => self.handle_record(r),
                    Err(e) => self.report.warn(format!(
                        "record (opcode 0x{opcode:02x}) at byte {pos} unreadable: {e}"
                    )),
                },
                op::DATA_END | op::FOOTER => break,
                _ => {} // message indexes, statistics, ... are not needed
            }
            pos = end as u64;
        }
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
            Record::Metadata(m) => self.add_metadata(m),
            Record::Attachment { header, data, .. } => {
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
        let Some((role, index, schema_name)) = halc_topic(topic) else {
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
            if sdata[..] != *expected_schema(role, index, layout).as_bytes() {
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
                    Role::Controller => AnyAssembly::Controller(Assembly::new(layout)),
                    Role::Plant => AnyAssembly::Plant(Assembly::new(layout)),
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
                index,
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
                a.add(info.index, data, &mut self.report, &info.topic)
            }
            Some(AnyAssembly::Plant(a)) => a.add(info.index, data, &mut self.report, &info.topic),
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
        let (cycles, final_command, events) = match assembly {
            AnyAssembly::Controller(a) => {
                let (c, last, e) = a.finish(&mut self.report);
                let last = last.map(|mut r| {
                    r.flags |= cycle_flags::FINAL_COMMAND;
                    r
                });
                (LogCycles::Controller(c), last, e)
            }
            AnyAssembly::Plant(a) => {
                let (c, _, e) = a.finish(&mut self.report);
                (LogCycles::Plant(c), None, e)
            }
        };
        Ok(LogReader {
            path: self.path,
            role,
            layout,
            run: self.run,
            final_info: self.final_info,
            event_tables: self.event_tables,
            urdfs: self.urdfs,
            cycles,
            final_command,
            events,
            report: self.report,
        })
    }
}
