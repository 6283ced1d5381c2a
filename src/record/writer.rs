//! The writer thread: drains the recording ring, encodes each record to its channels (CDR) and
//! writes them to MCAP with zstd chunks, closing a chunk every `chunk_ms` (or `chunk_bytes`),
//! calling `sync_data` every `sync_interval_s`, and finalising (summary + index) on
//! [`WriterHandle::finish`]. It runs at normal priority (it resets its own scheduling policy to
//! `SCHED_OTHER`) and never on the real-time thread: closing a chunk can take tens of ms.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::mpsc;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Attachment, McapError};

use super::encode::{encode_change, encode_cycle, encode_event, CdrError};
use super::files::{LogAccess, LogFileError};
use super::records::{ChangeRecord, EventCode, EventRecord, Severity};
use super::ring::{DropCounter, DropCounts, Entry, Recorder, Shared};
use super::schema::Channel as _;
use super::schema::{
    change_schema_text, cycle_schema_text, event_schema_text, schema_names, CycleRecord, LogLayout,
    LOG_FORMAT_VERSION, MESSAGE_ENCODING, SCHEMA_ENCODING,
};
use super::tap::MessageTap;
use crate::config::{Config, UrdfFile};

/// Name of the metadata record written when a file is opened.
pub const RUN_METADATA_NAME: &str = "halc.run";
/// Name of the metadata record written when a file is finalised.
pub const FINAL_METADATA_NAME: &str = "halc.final";
/// Name of the metadata record with the event code table (name -> code, [`EventCode::ALL`]),
/// written when a file is opened.
pub const EVENT_CODES_METADATA_NAME: &str = "halc.event_codes";
/// Name of the metadata record with the event severity table (name -> code, [`Severity::ALL`]).
pub const SEVERITIES_METADATA_NAME: &str = "halc.event_severities";
/// Name of the attachment holding the resolved config.
pub const CONFIG_ATTACHMENT_NAME: &str = "config.toml";
/// Media type of the attachments holding the URDF files the config read, each named by the
/// absolute path the stored config names.
pub const URDF_MEDIA_TYPE: &str = "application/xml";

/// Largest `chunk_bytes` accepted (the reader accepts chunks up to
/// [`super::RECORD_LENGTH_LIMIT`]) [bytes].
pub const MAX_CHUNK_BYTES: u64 = 16 << 20;

/// When to start a new file during a long run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rotation {
    /// After this much wall time in one file.
    Every(Duration),
    /// Once a file has reached this size [bytes] (checked at chunk boundaries).
    AtBytes(u64),
}

/// Settings of the recording path.
#[derive(Clone, Debug, PartialEq)]
pub struct RecorderOptions {
    /// Close (write out) the current chunk after this much wall time [ms]: bounds what a
    /// SIGKILL loses.
    pub chunk_ms: u64,
    /// Also close the chunk once this many uncompressed bytes are in it [bytes].
    pub chunk_bytes: u64,
    /// `sync_data` the file this often [s] (bounds what a power loss loses).
    pub sync_interval_s: f64,
    /// Ring capacity [records]; at 1 kHz, 8192 is about 8 s of writer stall.
    pub ring_capacity: usize,
    /// Optional file rotation.
    pub rotate: Option<Rotation>,
    /// Who may read the log files (owner only by default); an existing file is never
    /// overwritten.
    pub access: LogAccess,
    /// zstd compression level (0 = zstd's default).
    pub zstd_level: u32,
    /// Test hook: the writer sleeps this long after each record, to make it slower than the
    /// producer.
    #[doc(hidden)]
    pub test_write_delay: Option<Duration>,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self {
            chunk_ms: 100,
            chunk_bytes: 1 << 20,
            sync_interval_s: 2.0,
            ring_capacity: 8192,
            rotate: None,
            access: LogAccess::Owner,
            zstd_level: 0,
            test_write_delay: None,
        }
    }
}

/// Facts about the run written to the `halc.run` metadata record of every file.
#[derive(Clone, Debug, PartialEq)]
pub struct RunMetadata {
    /// The full resolved config (also attached as `config.toml`).
    pub config_toml: String,
    /// Array sizes of the records.
    pub layout: LogLayout,
    /// halc crate version.
    pub crate_version: String,
    /// Git revision of the build, if known.
    pub git_revision: Option<String>,
    /// Host name.
    pub host: String,
    /// The RT settings obtained (JSON object text).
    pub rt_obtained_json: String,
    /// Free-form extra entries (stored as `extra.<key>`).
    pub extra: BTreeMap<String, String>,
    /// The URDF files the config read ([`Config::urdf_files`]), attached with their exact
    /// text so that the log alone rebuilds the run's arm.
    pub urdfs: Vec<UrdfFile>,
}

impl RunMetadata {
    /// Metadata for this build on this host: crate version from Cargo, git revision from the
    /// `HALC_GIT_REVISION` build-time variable if set, `rt_obtained_json = "{}"`.
    pub fn new(config_toml: String, layout: LogLayout) -> Self {
        Self {
            config_toml,
            layout,
            crate_version: env!("CARGO_PKG_VERSION").to_string(),
            git_revision: option_env!("HALC_GIT_REVISION").map(str::to_string),
            host: host_name(),
            rt_obtained_json: "{}".to_string(),
            extra: BTreeMap::new(),
            urdfs: Vec::new(),
        }
    }

    /// [`RunMetadata::new`] with the URDF files `config` read.
    pub fn of_config(config: &Config, config_toml: String, layout: LogLayout) -> Self {
        Self {
            urdfs: config.urdf_files().into_iter().cloned().collect(),
            ..Self::new(config_toml, layout)
        }
    }
}

/// What a finished recording wrote.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RecordStats {
    /// Messages written per topic (all files).
    pub messages: BTreeMap<String, u64>,
    /// Per-cycle records written.
    pub cycles_written: u64,
    /// Events written.
    pub events_written: u64,
    /// Records dropped because the ring was full (must be 0 in normal runs).
    pub dropped: DropCounts,
    /// Records refused because their `dof`/`n_params` did not match the log layout.
    pub rejected_cycles: u64,
    /// Total size of the files [bytes].
    pub bytes: u64,
    /// The files written, in order.
    pub files: Vec<PathBuf>,
}

/// Starting, running or finishing a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordWriteError {
    /// `dof` / `n_params` outside the record capacities.
    #[error("log layout dof={dof}, n_params={n_params} is outside the record capacities")]
    InvalidLayout {
        /// Requested joints.
        dof: usize,
        /// Requested parameters.
        n_params: usize,
    },
    /// An option is out of range.
    #[error("invalid recorder option: {0}")]
    InvalidOptions(&'static str),
    /// The log file could not be created (it exists, or the OS refused).
    #[error(transparent)]
    File(#[from] LogFileError),
    /// A second handle on the new log file could not be opened.
    #[error("cannot create log file {path}")]
    Create {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Writing, flushing or syncing the file failed.
    #[error("I/O error on log file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("MCAP error on log file {path}: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The mcap crate's error.
        source: McapError,
    },
    /// A record could not be encoded.
    #[error("cannot encode a message for {topic}: {source}")]
    Encode {
        /// The channel.
        topic: &'static str,
        /// The encoder's error.
        source: CdrError,
    },
    /// The writer thread could not be started.
    #[error("cannot start the writer thread: {0}")]
    Spawn(std::io::Error),
    /// The writer thread panicked.
    #[error("the record writer thread panicked")]
    WriterPanicked,
}

/// Entry point of the recording path.
pub struct RecordWriter;

impl RecordWriter {
    /// Creates `path` (and, with rotation, `<stem>-0001.mcap`, ... later), writes the schemas,
    /// channels, the `halc.run` metadata, the `config.toml` attachment and one attachment per
    /// URDF file ([`RunMetadata::urdfs`]), and starts the
    /// writer thread. Returns the real-time [`Recorder`] and the [`WriterHandle`].
    pub fn spawn<R: CycleRecord>(
        path: impl AsRef<Path>,
        options: RecorderOptions,
        meta: RunMetadata,
    ) -> Result<(Recorder<R>, WriterHandle), RecordWriteError> {
        Self::spawn_with_tap(Some(path.as_ref()), options, meta, None)
    }

    /// [`RecordWriter::spawn`] with a [`MessageTap`] that is offered every message after it is
    /// encoded (the live view). With `path = None` no file is written: the thread drains the
    /// ring and feeds only the tap (a run with recording off and the live view on); its
    /// [`RecordStats`] then count the records drained, with no files and 0 bytes.
    pub fn spawn_with_tap<R: CycleRecord>(
        path: Option<&Path>,
        options: RecorderOptions,
        meta: RunMetadata,
        tap: Option<Box<dyn MessageTap>>,
    ) -> Result<(Recorder<R>, WriterHandle), RecordWriteError> {
        let requested = meta.layout;
        if LogLayout::new(requested.dof, requested.n_params).is_none() {
            return Err(RecordWriteError::InvalidLayout {
                dof: requested.dof,
                n_params: requested.n_params,
            });
        }
        // Normalise (plant records have no parameters).
        let mut meta = meta;
        meta.layout = R::blank(requested).layout();
        validate_options(&options)?;

        let segment = match path {
            Some(path) => Some(Segment::open::<R>(path, 0, &options, &meta)?),
            None => None,
        };
        let path = path.map(Path::to_path_buf).unwrap_or_default();
        let shared = Arc::new(Shared::default());
        let (producer, consumer) = rtrb::RingBuffer::new(options.ring_capacity);
        let (control_tx, control_rx) = mpsc::channel();

        let mut thread = WriterThread::<R> {
            consumer,
            control: control_rx,
            shared: shared.clone(),
            messages: vec![0; R::CHANNELS.len()],
            events_written: 0,
            changes_written: 0,
            rejected: 0,
            buf: Vec::with_capacity(1024),
            files: segment
                .is_some()
                .then(|| path.clone())
                .into_iter()
                .collect(),
            closed_bytes: 0,
            base_path: path.clone(),
            segment_index: 0,
            segment_cycles: 0,
            segment_events: 0,
            unflushed_bytes: 0,
            last_flush: Instant::now(),
            last_sync: Instant::now(),
            segment,
            tap,
            options,
            meta,
        };
        let join = std::thread::Builder::new()
            .name("halc-record".into())
            .spawn(move || {
                // Set on every way out but success, a panic included: the loop polls it.
                let failed = FailedOnExit(thread.shared.clone());
                crate::rt::set_normal_priority();
                let result = thread.run();
                if result.is_ok() {
                    std::mem::forget(failed);
                }
                result
            })
            .map_err(RecordWriteError::Spawn)?;

        Ok((
            Recorder::new(producer, shared.clone()),
            WriterHandle {
                thread: Some(join),
                control: control_tx,
                shared,
                path,
            },
        ))
    }
}

fn validate_options(o: &RecorderOptions) -> Result<(), RecordWriteError> {
    if o.chunk_ms == 0 {
        return Err(RecordWriteError::InvalidOptions("chunk_ms must be > 0"));
    }
    if o.chunk_bytes == 0 || o.chunk_bytes > MAX_CHUNK_BYTES {
        return Err(RecordWriteError::InvalidOptions(
            "chunk_bytes must be in 1..=16 MiB",
        ));
    }
    if !(o.sync_interval_s.is_finite() && o.sync_interval_s > 0.0) {
        return Err(RecordWriteError::InvalidOptions(
            "sync_interval_s must be finite and > 0",
        ));
    }
    if o.ring_capacity == 0 {
        return Err(RecordWriteError::InvalidOptions(
            "ring_capacity must be > 0",
        ));
    }
    match o.rotate {
        Some(Rotation::Every(d)) if d.is_zero() => Err(RecordWriteError::InvalidOptions(
            "rotation duration must be > 0",
        )),
        Some(Rotation::AtBytes(0)) => Err(RecordWriteError::InvalidOptions(
            "rotation size must be > 0",
        )),
        _ => Ok(()),
    }
}

enum Control {
    Finish(Option<String>),
}

/// Sets `writer_failed` when dropped: the writer thread forgets it only after a successful run,
/// so an error and a panic (unwinding drops it) both raise the flag.
struct FailedOnExit(Arc<Shared>);

impl Drop for FailedOnExit {
    fn drop(&mut self) {
        self.0.writer_failed.store(true, Ordering::Release);
    }
}

/// Owns the writer thread. Call [`WriterHandle::finish`] after the loop has stopped pushing;
/// dropping the handle finalises the file without a final summary.
pub struct WriterHandle {
    thread: Option<JoinHandle<Result<RecordStats, RecordWriteError>>>,
    control: mpsc::Sender<Control>,
    shared: Arc<Shared>,
    path: PathBuf,
}

impl WriterHandle {
    /// Drains the ring, writes the `halc.final` metadata (drop counts, `final_summary_json`)
    /// and finalises the file (summary section and indexes), then syncs it. Records pushed
    /// after this call starts may be lost.
    pub fn finish(
        mut self,
        final_summary_json: Option<String>,
    ) -> Result<RecordStats, RecordWriteError> {
        let thread = self.thread.take().ok_or(RecordWriteError::WriterPanicked)?;
        // A send error means the thread already stopped (on an error); join reports it.
        let _ = self.control.send(Control::Finish(final_summary_json));
        thread
            .join()
            .map_err(|_| RecordWriteError::WriterPanicked)?
    }

    /// The drop counters.
    pub fn drop_counter(&self) -> DropCounter {
        DropCounter::new(self.shared.clone())
    }

    /// The first file of the recording (empty without files: [`RecordWriter::spawn_with_tap`]).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The writer thread has stopped (only before `finish` if it failed).
    pub fn is_stopped(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }
}

impl Drop for WriterHandle {
    fn drop(&mut self) {
        if let Some(thread) = self.thread.take() {
            let _ = self.control.send(Control::Finish(None));
            let _ = thread.join();
        }
    }
}

/// One open MCAP file.
struct Segment {
    mcap: mcap::Writer<BufWriter<File>>,
    /// A second handle on the same file for `sync_data` and its length.
    file: File,
    path: PathBuf,
    cycle_channels: Vec<u16>,
    event_channel: u16,
    /// `/controller/changes` (controller logs only).
    change_channel: Option<u16>,
    opened: Instant,
}

impl Segment {
    fn open<R: CycleRecord>(
        path: &Path,
        index: u32,
        options: &RecorderOptions,
        meta: &RunMetadata,
    ) -> Result<Self, RecordWriteError> {
        let file = options.access.create_file(path)?;
        let sync_handle = file
            .try_clone()
            .map_err(|source| RecordWriteError::Create {
                path: path.to_path_buf(),
                source,
            })?;
        let mcap_err = |source| RecordWriteError::Mcap {
            path: path.to_path_buf(),
            source,
        };
        // Buffered chunks (`disable_seeking`): a chunk reaches the file only when complete, so
        // a crashed file ends with whole chunks (plus at most a partial last write).
        // Chunks are closed by this writer at record boundaries, not by the crate's size cap.
        let mut mcap = mcap::WriteOptions::new()
            .profile("ros2")
            .library(format!("halc {}", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(options.zstd_level)
            .compression_threads(0)
            .chunk_size(None)
            .disable_seeking(true)
            .create(BufWriter::with_capacity(256 * 1024, file))
            .map_err(mcap_err)?;

        let layout = meta.layout;
        let mut channel_meta = BTreeMap::new();
        channel_meta.insert("dof".to_string(), layout.dof.to_string());
        channel_meta.insert("n_params".to_string(), layout.n_params.to_string());
        channel_meta.insert("halc_format".to_string(), LOG_FORMAT_VERSION.to_string());
        channel_meta.insert("role".to_string(), R::ROLE.as_str().to_string());

        let mut cycle_channels = Vec::new();
        for &channel in R::CHANNELS {
            let spec = channel.spec();
            let text = cycle_schema_text::<R>(channel, layout);
            let schema = mcap
                .add_schema(spec.schema_name, SCHEMA_ENCODING, text.as_bytes())
                .map_err(mcap_err)?;
            let id = mcap
                .add_channel(schema, spec.topic, MESSAGE_ENCODING, &channel_meta)
                .map_err(mcap_err)?;
            cycle_channels.push(id);
        }
        let schema = mcap
            .add_schema(
                schema_names::EVENT,
                SCHEMA_ENCODING,
                event_schema_text().as_bytes(),
            )
            .map_err(mcap_err)?;
        let event_channel = mcap
            .add_channel(schema, R::EVENTS_TOPIC, MESSAGE_ENCODING, &channel_meta)
            .map_err(mcap_err)?;
        let change_channel = match R::CHANGES_TOPIC {
            Some(topic) => {
                let schema = mcap
                    .add_schema(
                        schema_names::CHANGE,
                        SCHEMA_ENCODING,
                        change_schema_text().as_bytes(),
                    )
                    .map_err(mcap_err)?;
                Some(
                    mcap.add_channel(schema, topic, MESSAGE_ENCODING, &channel_meta)
                        .map_err(mcap_err)?,
                )
            }
            None => None,
        };

        // The channel definitions are closed in their own small first chunk by the metadata
        // write below, so a damaged data chunk never hides them.
        let now = monotonic_ns();
        let mut run = BTreeMap::new();
        run.insert("format_version".into(), LOG_FORMAT_VERSION.into());
        run.insert("role".into(), R::ROLE.as_str().into());
        run.insert("crate_version".into(), meta.crate_version.clone());
        if let Some(rev) = &meta.git_revision {
            run.insert("git_revision".into(), rev.clone());
        }
        run.insert("host".into(), meta.host.clone());
        run.insert("config_toml".into(), meta.config_toml.clone());
        run.insert("rt_obtained_json".into(), meta.rt_obtained_json.clone());
        run.insert("dof".into(), layout.dof.to_string());
        run.insert("n_params".into(), layout.n_params.to_string());
        run.insert("segment".into(), index.to_string());
        run.insert("opened_monotonic_ns".into(), now.to_string());
        for (k, v) in &meta.extra {
            run.insert(format!("extra.{k}"), v.clone());
        }
        mcap.write_metadata(&Metadata {
            name: RUN_METADATA_NAME.into(),
            metadata: run,
        })
        .map_err(mcap_err)?;
        mcap.write_metadata(&Metadata {
            name: EVENT_CODES_METADATA_NAME.into(),
            metadata: EventCode::ALL
                .into_iter()
                .map(|c| (c.name().to_owned(), c.code().to_string()))
                .collect(),
        })
        .map_err(mcap_err)?;
        mcap.write_metadata(&Metadata {
            name: SEVERITIES_METADATA_NAME.into(),
            metadata: Severity::ALL
                .into_iter()
                .map(|s| (s.name().to_owned(), s.code().to_string()))
                .collect(),
        })
        .map_err(mcap_err)?;
        mcap.attach(&Attachment {
            log_time: now,
            create_time: now,
            name: CONFIG_ATTACHMENT_NAME.into(),
            media_type: "application/toml".into(),
            data: std::borrow::Cow::Borrowed(meta.config_toml.as_bytes()),
        })
        .map_err(mcap_err)?;
        for urdf in &meta.urdfs {
            mcap.attach(&Attachment {
                log_time: now,
                create_time: now,
                name: urdf.path().display().to_string(),
                media_type: URDF_MEDIA_TYPE.into(),
                data: std::borrow::Cow::Borrowed(urdf.text().as_bytes()),
            })
            .map_err(mcap_err)?;
        }
        mcap.flush().map_err(mcap_err)?;

        Ok(Self {
            mcap,
            file: sync_handle,
            path: path.to_path_buf(),
            cycle_channels,
            event_channel,
            change_channel,
            opened: Instant::now(),
        })
    }

    fn mcap_err(&self, source: McapError) -> RecordWriteError {
        RecordWriteError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    fn io_err(&self, source: std::io::Error) -> RecordWriteError {
        RecordWriteError::Io {
            path: self.path.clone(),
            source,
        }
    }

    /// Writes the final metadata, the summary and the footer, and syncs. Returns the file size.
    fn close(self, final_meta: BTreeMap<String, String>) -> Result<u64, RecordWriteError> {
        let Segment {
            mut mcap,
            file,
            path,
            ..
        } = self;
        let mcap_err = |source| RecordWriteError::Mcap {
            path: path.clone(),
            source,
        };
        let io_err = |source| RecordWriteError::Io {
            path: path.clone(),
            source,
        };
        mcap.write_metadata(&Metadata {
            name: FINAL_METADATA_NAME.into(),
            metadata: final_meta,
        })
        .map_err(mcap_err)?;
        mcap.finish().map_err(mcap_err)?;
        mcap.into_inner().flush().map_err(io_err)?;
        file.sync_all().map_err(io_err)?;
        Ok(file.metadata().map_err(io_err)?.len())
    }
}

struct WriterThread<R: CycleRecord> {
    consumer: rtrb::Consumer<Entry<R>>,
    control: mpsc::Receiver<Control>,
    shared: Arc<Shared>,
    options: RecorderOptions,
    meta: RunMetadata,
    /// The open file; `None` for a tap-only writer (no recording, live view on).
    segment: Option<Segment>,
    tap: Option<Box<dyn MessageTap>>,
    base_path: PathBuf,
    segment_index: u32,
    messages: Vec<u64>,
    events_written: u64,
    changes_written: u64,
    rejected: u64,
    segment_cycles: u64,
    segment_events: u64,
    buf: Vec<u8>,
    files: Vec<PathBuf>,
    closed_bytes: u64,
    unflushed_bytes: u64,
    last_flush: Instant,
    last_sync: Instant,
}

impl<R: CycleRecord> WriterThread<R> {
    fn run(&mut self) -> Result<RecordStats, RecordWriteError> {
        let chunk = Duration::from_millis(self.options.chunk_ms);
        // Validated finite and > 0; beyond `Duration::MAX` it means never.
        let sync =
            Duration::try_from_secs_f64(self.options.sync_interval_s).unwrap_or(Duration::MAX);
        let poll = (chunk / 10).clamp(Duration::from_millis(1), Duration::from_millis(5));
        loop {
            let finish = match self.control.try_recv() {
                Ok(Control::Finish(json)) => Some(json),
                Err(mpsc::TryRecvError::Empty) => None,
                Err(mpsc::TryRecvError::Disconnected) => Some(None),
            };
            let mut popped = 0usize;
            while let Ok(entry) = self.consumer.pop() {
                self.write_entry(&entry)?;
                popped += 1;
                self.maybe_flush(chunk, sync)?;
                if finish.is_none() && popped >= 1024 {
                    break; // look at the control channel now and then under a backlog
                }
            }
            self.maybe_flush(chunk, sync)?;
            if let Some(json) = finish {
                return self.finish(json);
            }
            if popped == 0 {
                std::thread::sleep(poll);
            }
        }
    }

    fn write_entry(&mut self, entry: &Entry<R>) -> Result<(), RecordWriteError> {
        match entry {
            Entry::Cycle(rec) => {
                let layout = self.meta.layout;
                if rec.layout() != layout {
                    self.rejected += 1;
                    return Ok(());
                }
                for (c, &channel) in R::CHANNELS.iter().enumerate() {
                    if !rec.writes(channel) {
                        continue;
                    }
                    let t = rec.message_times(channel);
                    let tapped = self
                        .tap
                        .as_mut()
                        .is_some_and(|tap| tap.wants(c, t.log_time_ns));
                    self.messages[c] += 1;
                    if self.segment.is_none() && !tapped {
                        continue;
                    }
                    // The one encoding of a record: the same bytes go to the file and the tap.
                    encode_cycle(rec, channel, layout, &mut self.buf).map_err(|source| {
                        RecordWriteError::Encode {
                            topic: channel.spec().topic,
                            source,
                        }
                    })?;
                    if let Some(seg) = self.segment.as_mut() {
                        let header = MessageHeader {
                            channel_id: seg.cycle_channels[c],
                            sequence: rec.cycle() as u32,
                            log_time: t.log_time_ns,
                            publish_time: t.publish_time_ns,
                        };
                        seg.mcap
                            .write_to_known_channel(&header, &self.buf)
                            .map_err(|e| seg.mcap_err(e))?;
                        self.unflushed_bytes += self.buf.len() as u64 + 31;
                    }
                    if let (true, Some(tap)) = (tapped, self.tap.as_mut()) {
                        tap.offer(c, t.log_time_ns, &self.buf);
                    }
                }
                // The final command alone (no joint_state) is not a cycle.
                if rec.writes(R::CHANNELS[0]) {
                    self.segment_cycles += 1;
                }
                if let Some(d) = self.options.test_write_delay {
                    std::thread::sleep(d);
                }
            }
            Entry::Event(ev) => {
                self.write_event(ev)?;
            }
            Entry::Change { stamp_ns, change } => {
                for rec in change.change_records(*stamp_ns) {
                    self.write_change(&rec)?;
                }
            }
        }
        Ok(())
    }

    /// One key of an applied change on the changes channel, and its event.
    fn write_change(&mut self, rec: &ChangeRecord) -> Result<(), RecordWriteError> {
        let Some(topic) = R::CHANGES_TOPIC else {
            self.rejected += 1;
            return Ok(());
        };
        self.changes_written += 1;
        let c = R::CHANNELS.len() + 1;
        let tapped = self
            .tap
            .as_mut()
            .is_some_and(|tap| tap.wants(c, rec.stamp_ns));
        if self.segment.is_some() || tapped {
            // The one encoding of a change: the same bytes go to the file and the tap.
            encode_change(rec, &mut self.buf)
                .map_err(|source| RecordWriteError::Encode { topic, source })?;
        }
        if let Some(seg) = self.segment.as_mut() {
            let header = MessageHeader {
                channel_id: seg
                    .change_channel
                    .expect("a changes channel for CHANGES_TOPIC"),
                sequence: rec.cycle as u32,
                log_time: rec.stamp_ns,
                publish_time: rec.stamp_ns,
            };
            seg.mcap
                .write_to_known_channel(&header, &self.buf)
                .map_err(|e| seg.mcap_err(e))?;
            self.unflushed_bytes += self.buf.len() as u64 + 31;
        }
        if let (true, Some(tap)) = (tapped, self.tap.as_mut()) {
            tap.offer(c, rec.stamp_ns, &self.buf);
        }
        let text = format!(
            "change {} ({}): {} = {}",
            rec.change_id, rec.source, rec.key, rec.new_value
        );
        self.write_event(&EventRecord::new(
            rec.stamp_ns,
            rec.cycle,
            EventCode::ParameterChange,
            Severity::Info,
            &text,
        ))
    }

    fn write_event(&mut self, ev: &EventRecord) -> Result<(), RecordWriteError> {
        let c = R::CHANNELS.len();
        if let Some(tap) = self.tap.as_mut() {
            tap.event(ev);
        }
        let tapped = self
            .tap
            .as_mut()
            .is_some_and(|tap| tap.wants(c, ev.stamp_ns));
        self.events_written += 1;
        self.segment_events += 1;
        if self.segment.is_none() && !tapped {
            return Ok(());
        }
        encode_event(ev, &mut self.buf).map_err(|source| RecordWriteError::Encode {
            topic: R::EVENTS_TOPIC,
            source,
        })?;
        if let Some(seg) = self.segment.as_mut() {
            let header = MessageHeader {
                channel_id: seg.event_channel,
                sequence: ev.cycle as u32,
                log_time: ev.stamp_ns,
                publish_time: ev.stamp_ns,
            };
            seg.mcap
                .write_to_known_channel(&header, &self.buf)
                .map_err(|e| seg.mcap_err(e))?;
            self.unflushed_bytes += self.buf.len() as u64 + 31;
        }
        if let (true, Some(tap)) = (tapped, self.tap.as_mut()) {
            tap.offer(c, ev.stamp_ns, &self.buf);
        }
        Ok(())
    }

    fn maybe_flush(&mut self, chunk: Duration, sync: Duration) -> Result<(), RecordWriteError> {
        let now = Instant::now();
        let due = now.duration_since(self.last_flush) >= chunk;
        let Some(seg) = self.segment.as_mut() else {
            return Ok(()); // tap only: no file
        };
        if self.unflushed_bytes > 0 && (due || self.unflushed_bytes >= self.options.chunk_bytes) {
            seg.mcap.flush().map_err(|e| seg.mcap_err(e))?;
            self.unflushed_bytes = 0;
            self.last_flush = now;
            self.maybe_rotate()?;
        } else if due {
            self.last_flush = now;
        }
        if now.duration_since(self.last_sync) >= sync {
            let Some(seg) = self.segment.as_mut() else {
                return Ok(());
            };
            seg.file.sync_data().map_err(|e| seg.io_err(e))?;
            self.last_sync = now;
        }
        Ok(())
    }

    fn maybe_rotate(&mut self) -> Result<(), RecordWriteError> {
        let (Some(rotation), Some(seg)) = (self.options.rotate, self.segment.as_mut()) else {
            return Ok(());
        };
        let due = match rotation {
            Rotation::Every(d) => seg.opened.elapsed() >= d,
            Rotation::AtBytes(limit) => {
                seg.file.metadata().map_err(|e| seg.io_err(e))?.len() >= limit
            }
        };
        if !due {
            return Ok(());
        }
        let next_index = self.segment_index + 1;
        let next_path = segment_path(&self.base_path, next_index);
        let final_meta = self.final_metadata(None, false, Some(&next_path));
        if let Some(old) = self.segment.take() {
            self.closed_bytes += old.close(final_meta)?;
        }
        self.segment = Some(Segment::open::<R>(
            &next_path,
            next_index,
            &self.options,
            &self.meta,
        )?);
        self.segment_index = next_index;
        self.segment_cycles = 0;
        self.segment_events = 0;
        self.files.push(next_path);
        Ok(())
    }

    fn final_metadata(
        &self,
        summary_json: Option<String>,
        last: bool,
        next: Option<&Path>,
    ) -> BTreeMap<String, String> {
        let drops = self.drops();
        let mut m = BTreeMap::new();
        m.insert("dropped_cycles".into(), drops.cycles.to_string());
        m.insert("dropped_events".into(), drops.events.to_string());
        m.insert("rejected_cycles".into(), self.rejected.to_string());
        m.insert("cycles_written".into(), self.segment_cycles.to_string());
        m.insert("events_written".into(), self.segment_events.to_string());
        m.insert("segment".into(), self.segment_index.to_string());
        m.insert("last_segment".into(), last.to_string());
        if let Some(next) = next.and_then(Path::file_name) {
            m.insert("next_file".into(), next.to_string_lossy().into_owned());
        }
        if let Some(json) = summary_json {
            m.insert("summary_json".into(), json);
        }
        m
    }

    fn drops(&self) -> DropCounts {
        DropCounts {
            cycles: self.shared.dropped_cycles.load(Ordering::Relaxed),
            events: self.shared.dropped_events.load(Ordering::Relaxed),
        }
    }

    fn finish(&mut self, summary_json: Option<String>) -> Result<RecordStats, RecordWriteError> {
        while let Ok(entry) = self.consumer.pop() {
            self.write_entry(&entry)?;
            if self.unflushed_bytes >= self.options.chunk_bytes {
                if let Some(seg) = self.segment.as_mut() {
                    seg.mcap.flush().map_err(|e| seg.mcap_err(e))?;
                }
                self.unflushed_bytes = 0;
            }
        }
        let final_meta = self.final_metadata(summary_json, true, None);
        if let Some(seg) = self.segment.take() {
            self.closed_bytes += seg.close(final_meta)?;
        }
        let mut messages = BTreeMap::new();
        for (channel, n) in R::CHANNELS.iter().zip(&self.messages) {
            messages.insert(channel.spec().topic.to_string(), *n);
        }
        messages.insert(R::EVENTS_TOPIC.to_string(), self.events_written);
        if let Some(topic) = R::CHANGES_TOPIC {
            messages.insert(topic.to_string(), self.changes_written);
        }
        Ok(RecordStats {
            cycles_written: self.messages.first().copied().unwrap_or(0),
            events_written: self.events_written,
            messages,
            dropped: self.drops(),
            rejected_cycles: self.rejected,
            bytes: self.closed_bytes,
            files: self.files.clone(),
        })
    }
}

/// Path of rotation segment `index`: `index` 0 is `base` itself, then `<stem>-0001.<ext>`, ...
pub fn segment_path(base: &Path, index: u32) -> PathBuf {
    if index == 0 {
        return base.to_path_buf();
    }
    let stem = base
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match base.extension() {
        Some(ext) => format!("{stem}-{index:04}.{}", ext.to_string_lossy()),
        None => format!("{stem}-{index:04}"),
    };
    base.with_file_name(name)
}

/// `CLOCK_MONOTONIC` now [ns].
pub(crate) fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn host_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for `buf.len()` bytes; gethostname NUL-terminates on success.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return String::new();
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_segments_are_numbered_after_the_stem() {
        let base = Path::new("/tmp/logs/run.mcap");
        assert_eq!(segment_path(base, 0), base);
        assert_eq!(segment_path(base, 1), Path::new("/tmp/logs/run-0001.mcap"));
        assert_eq!(segment_path(Path::new("x"), 12), Path::new("x-0012"));
    }

    #[test]
    fn out_of_range_options_are_refused() {
        let bad = [
            RecorderOptions {
                chunk_ms: 0,
                ..Default::default()
            },
            RecorderOptions {
                ring_capacity: 0,
                ..Default::default()
            },
            RecorderOptions {
                sync_interval_s: f64::NAN,
                ..Default::default()
            },
            RecorderOptions {
                rotate: Some(Rotation::AtBytes(0)),
                ..Default::default()
            },
        ];
        for o in &bad {
            assert!(matches!(
                validate_options(o),
                Err(RecordWriteError::InvalidOptions(_))
            ));
        }
        assert!(validate_options(&RecorderOptions::default()).is_ok());
    }
}
