//! Recording: every cycle of both processes to MCAP, without disturbing the loop.
//!
//! # Path of a record
//! The real-time thread fills a fixed-size `Copy` record ([`ControllerCycleRecord`] or
//! [`PlantCycleRecord`], arrays sized [`MAX_DOF`] / [`MAX_PARAMS`]) and calls
//! [`Recorder::push`]: a wait-free copy into a bounded SPSC ring (`rtrb`). A full ring drops the
//! record and counts it ([`DropCounts`]); `push` never blocks or allocates. Rare events
//! (faults, watchdog trips) go through the same ring as [`EventRecord`]s
//! ([`Recorder::push_event`]), built without allocating.
//!
//! The writer thread ([`RecordWriter::spawn`], normal priority) drains the ring, encodes each
//! record to its channels and writes MCAP:
//! - zstd-compressed chunks (zstd worker threads set to 0, so no extra threads compete), each
//!   closed after `chunk_ms` (default 100 ms) of wall time or `chunk_bytes`, always at a
//!   record boundary. Chunks are buffered in memory and written whole, so a SIGKILL loses at
//!   most the open chunk (~100 ms) plus what was still in the ring;
//! - `sync_data` every `sync_interval_s` (default 2 s) against power loss;
//! - with a [`MessageTap`] ([`RecordWriter::spawn_with_tap`], the live view of
//!   [`crate::live`]), each message, once encoded, is offered to the tap too: the same bytes and
//!   log time as in the file. Without a path the writer writes no file and only feeds the tap
//!   (recording off, live view on);
//! - [`WriterHandle::finish`] drains the ring, writes the `halc.final` metadata (drop counts,
//!   the run summary JSON) and finalises the file (summary section, chunk/metadata/attachment
//!   indexes, footer). Dropping the handle finalises too, without a summary.
//!
//! Every file starts with the channel definitions in a small chunk of their own, then a
//! `halc.run` metadata record (full resolved `config_toml`, crate version, git revision,
//! host, `rt_obtained_json`, dof, n_params, `extra.*`), the config as attachment
//! `config.toml` and, for a URDF arm, the exact text of each URDF file the config read
//! (the controller's and the plant's if another) as an attachment named by the absolute path
//! the stored config names (media type [`URDF_MEDIA_TYPE`]). [`LogReader::stored_config`]
//! resolves the config from those copies, so the log alone rebuilds the run's arms.
//!
//! # Rotation
//! With [`RecorderOptions::rotate`] = [`Rotation::Every`]`(duration)` or
//! [`Rotation::AtBytes`]`(size)` the writer closes the current file at the next chunk
//! boundary after the limit (finalised like a normal file, its `halc.final` naming
//! `next_file`) and continues in `<stem>-0001.mcap`, `<stem>-0002.mcap`, ... next to the
//! first file ([`segment_path`]). Each file is self-contained (schemas, channels, metadata,
//! attachment) and readable on its own; cycle numbers continue across files.
//!
//! # Channels
//! ros2msg schemas (generated at run time for the run's dof: `float64[2] q`), CDR
//! little-endian messages with the 4-byte encapsulation header, each with a
//! `builtin_interfaces/Time stamp` first and its `uint64 cycle` (or `seq`) second. MCAP
//! `sequence` is the low 32 bits of the cycle number. Times are `CLOCK_MONOTONIC` ns in both
//! processes, so both logs open together in Foxglove.
//!
//! | topic | schema | log_time / publish_time |
//! |---|---|---|
//! | `/controller/joint_state` | `JointStateSample`: state_seq, state_stamp_ns, q, qd, status | wake / plant stamp |
//! | `/controller/torque_command` | `TorqueCommandSample`: command_seq, answers_seq, stamp_ns, mode, tau, u_a, u_l, u_pd, saturated_mask | publish / command stamp |
//! | `/controller/state` | `ControllerState`: q_d, qd_d, qdd_d, error, s, theta_hat | publish / publish |
//! | `/controller/loop_timing` | `LoopTiming`: slot_start_ns, wake_ns, publish_ns, lateness_ns, compute_ns, flags, skipped_before (+ lateness_us, compute_us, late, deadline_miss, stale, saturated for plotting) | slot start |
//! | `/controller/changes` | `ParameterChange`: stamp_ns, cycle, change_id, t_s, switch_at_s, source, key, old_value, new_value (one message per key of an applied change; also an event `PARAMETER_CHANGE`) | applied / applied |
//! | `/controller/events`, `/plant/events` | `Event`: stamp_ns, cycle, code, severity, text | event stamp |
//! | `/plant/state` | `PlantState`: seq, q, qd, tau_applied, command_seq, status | stamp / stamp |
//! | `/plant/timing` | `PlantTiming`: seq, stamp_ns, wake_ns, lateness_ns, fresh_command, clock_mode (+ lateness_us) | stamp / wake |
//!
//! A record holds true values or is not written: a stale controller cycle (no fresh state,
//! nothing computed, nothing sent; flag `stale` in its loop timing) has its joint_state (the
//! state last received) and loop_timing messages only, and the torque-off that ends every run
//! is one last `/controller/torque_command` message (cycle: the slot after the last one run;
//! [`LogReader::final_command`]), so that topic holds exactly the commands sent.
//!
//! Open a log in Foxglove with *Open local file*, then *Import layout* with
//! `config/foxglove-layout.json` (the paper's arm) or the `foxglove-layout.json` `halc plot`
//! writes for the log's joints; in Python use `mcap` + `mcap-ros2-support`
//! (`examples/plot_log.py`).
//!
//! # Reading
//! [`LogReader::open`] is the one reader: summary fast path for finished files, a linear walk
//! for crashed ones, every chunk CRC-checked, every length bounded; damage becomes warnings in
//! its [`ReadReport`] or a [`RecordReadError`], never a panic. It streams: the cycles come from
//! [`LogReader::controller_cycles_iter`] / [`LogReader::plant_cycles_iter`] a chunk at a time, so
//! memory stays bounded whatever the log's length; what is not a regular file is refused.

mod encode;
mod fieldbus;
mod files;
mod reader;
mod records;
mod ring;
mod schema;
mod stored_config;
mod tap;
mod timing;
mod writer;

pub use encode::{
    decode_change, decode_cycle, decode_event, encode_change, encode_cycle, encode_event, CdrError,
};
pub use fieldbus::FieldbusCycle;
pub use files::{
    check_log_name, group_id, LogAccess, LogFileError, LogNameError, MAX_LOG_NAME_LEN,
};
pub use reader::{
    CycleIter, EventTables, FinalInfo, LogReader, ReadReport, RecordReadError, RunInfo,
    RECORD_LENGTH_LIMIT,
};
pub use records::{
    clock_mode, cycle_flags, ChangeLog, ChangeRecord, ControllerCycleRecord, EventCode,
    EventRecord, PlantCycleRecord, Severity, CHANGE_TEXT_CAPACITY, EVENT_TEXT_CAPACITY, MAX_DOF,
    MAX_PARAMS,
};
pub use ring::{DropCounter, DropCounts, Recorder};
pub use schema::{
    change_schema_text, cycle_schema_text, event_schema_text, first_difference, schema_names,
    topics, Assembled, Channel, ChannelSpec, ControllerChannel, CycleRecord, FieldDifference,
    FieldVisitor, LogLayout, MessageTimes, PlantChannel, Role, LOG_FORMAT_VERSION,
    MESSAGE_ENCODING, SCHEMA_ENCODING,
};
pub use stored_config::LogConfigError;
pub use tap::{tap_channels, MessageTap, TapChannel};
pub use writer::{
    segment_path, RecordStats, RecordWriteError, RecordWriter, RecorderOptions, Rotation,
    RunMetadata, WriterHandle, CONFIG_ATTACHMENT_NAME, EVENT_CODES_METADATA_NAME,
    FINAL_METADATA_NAME, MAX_CHUNK_BYTES, RUN_METADATA_NAME, SEVERITIES_METADATA_NAME,
    URDF_MEDIA_TYPE,
};
