//! The channel layout of the logs, defined once: each message is a function that walks the
//! fields of a record with a [`FieldVisitor`]. The same walk generates the ros2msg schema text
//! (for the dof of the run), encodes CDR, decodes CDR and compares records field by field, so
//! schema, encoder and decoder cannot drift apart.

use super::records::{
    ChangeRecord, ControllerCycleRecord, EventCode, EventRecord, PlantCycleRecord, Severity,
    EVENT_TEXT_CAPACITY, MAX_DOF, MAX_PARAMS,
};

/// Topic names of both logs.
pub mod topics {
    /// Controller: the joint state as received.
    pub const CONTROLLER_JOINT_STATE: &str = "/controller/joint_state";
    /// Controller: the torque command as sent, with its parts.
    pub const CONTROLLER_TORQUE_COMMAND: &str = "/controller/torque_command";
    /// Controller: desired trajectory, errors and the parameter estimate.
    pub const CONTROLLER_STATE: &str = "/controller/state";
    /// Controller: the loop timing of the cycle.
    pub const CONTROLLER_LOOP_TIMING: &str = "/controller/loop_timing";
    /// Controller: rare events (faults, stops).
    pub const CONTROLLER_EVENTS: &str = "/controller/events";
    /// Controller: applied parameter changes, one message per key.
    pub const CONTROLLER_CHANGES: &str = "/controller/changes";
    /// Plant: the true state and the torque applied.
    pub const PLANT_STATE: &str = "/plant/state";
    /// Plant: the step timing and command freshness.
    pub const PLANT_TIMING: &str = "/plant/timing";
    /// Plant (fieldbus drives only): working counter and raw drive words of the period.
    pub const PLANT_FIELDBUS: &str = "/plant/fieldbus";
    /// Plant: rare events (watchdog trips, rejected commands).
    pub const PLANT_EVENTS: &str = "/plant/events";
}

/// Schema names (ros2msg `package/msg/Type`).
pub mod schema_names {
    /// Schema of [`super::topics::CONTROLLER_JOINT_STATE`].
    pub const JOINT_STATE: &str = "halc_msgs/msg/JointStateSample";
    /// Schema of [`super::topics::CONTROLLER_TORQUE_COMMAND`].
    pub const TORQUE_COMMAND: &str = "halc_msgs/msg/TorqueCommandSample";
    /// Schema of [`super::topics::CONTROLLER_STATE`].
    pub const CONTROLLER_STATE: &str = "halc_msgs/msg/ControllerState";
    /// Schema of [`super::topics::CONTROLLER_LOOP_TIMING`].
    pub const LOOP_TIMING: &str = "halc_msgs/msg/LoopTiming";
    /// Schema of [`super::topics::PLANT_STATE`].
    pub const PLANT_STATE: &str = "halc_msgs/msg/PlantState";
    /// Schema of [`super::topics::PLANT_TIMING`].
    pub const PLANT_TIMING: &str = "halc_msgs/msg/PlantTiming";
    /// Schema of [`super::topics::PLANT_FIELDBUS`].
    pub const FIELDBUS_CYCLE: &str = "halc_msgs/msg/FieldbusCycle";
    /// Schema of both events topics.
    pub const EVENT: &str = "halc_msgs/msg/Event";
    /// Schema of [`super::topics::CONTROLLER_CHANGES`].
    pub const CHANGE: &str = "halc_msgs/msg/ParameterChange";
}

/// MCAP schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// MCAP message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "cdr";
/// Version of the halc log layout, written to the run metadata and channel metadata.
pub const LOG_FORMAT_VERSION: &str = "1";

/// Which process wrote a log.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Role {
    /// The controller daemon (`halc run`).
    Controller,
    /// The plant / drive process (`plant-sim`).
    Plant,
}

impl Role {
    /// `"controller"` or `"plant"`.
    pub const fn as_str(self) -> &'static str {
        match self {
            Role::Controller => "controller",
            Role::Plant => "plant",
        }
    }

    /// Parses [`Role::as_str`] back.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "controller" => Some(Role::Controller),
            "plant" => Some(Role::Plant),
            _ => None,
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Array sizes of a log: the schemas carry `float64[dof]` and `float64[n_params]` arrays.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct LogLayout {
    /// Joints, 1..=[`MAX_DOF`].
    pub dof: usize,
    /// Parameters of `theta_hat`, 0..=[`MAX_PARAMS`] (0 for plant logs).
    pub n_params: usize,
}

impl LogLayout {
    /// Checks the sizes against the record capacities.
    pub fn new(dof: usize, n_params: usize) -> Option<Self> {
        ((1..=MAX_DOF).contains(&dof) && n_params <= MAX_PARAMS).then_some(Self { dof, n_params })
    }
}

/// The per-cycle channels of one record type, as an enum; [`Channel::spec`] names its topic and
/// schema.
pub trait Channel: Copy + Eq + std::fmt::Debug + Send + Sync + 'static {
    /// Topic and schema name.
    fn spec(self) -> ChannelSpec;
}

/// The per-cycle channels of the controller's log.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControllerChannel {
    /// `/controller/joint_state`: the state as received.
    JointState,
    /// `/controller/torque_command`: the command as sent, with its parts.
    TorqueCommand,
    /// `/controller/state`: desired motion, error, `s`, `theta_hat`.
    State,
    /// `/controller/loop_timing`: the slot's timing and flags.
    LoopTiming,
}

impl Channel for ControllerChannel {
    fn spec(self) -> ChannelSpec {
        let (topic, schema_name) = match self {
            Self::JointState => (topics::CONTROLLER_JOINT_STATE, schema_names::JOINT_STATE),
            Self::TorqueCommand => (
                topics::CONTROLLER_TORQUE_COMMAND,
                schema_names::TORQUE_COMMAND,
            ),
            Self::State => (topics::CONTROLLER_STATE, schema_names::CONTROLLER_STATE),
            Self::LoopTiming => (topics::CONTROLLER_LOOP_TIMING, schema_names::LOOP_TIMING),
        };
        ChannelSpec { topic, schema_name }
    }
}

/// The per-cycle channels of the plant's log.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlantChannel {
    /// `/plant/state`: the true state and the torque applied.
    State,
    /// `/plant/timing`: the period's timing and command freshness.
    Timing,
    /// `/plant/fieldbus`: a fieldbus drive's working counter and raw drive words (only the
    /// periods of a drive that has them).
    Fieldbus,
}

impl Channel for PlantChannel {
    fn spec(self) -> ChannelSpec {
        let (topic, schema_name) = match self {
            Self::State => (topics::PLANT_STATE, schema_names::PLANT_STATE),
            Self::Timing => (topics::PLANT_TIMING, schema_names::PLANT_TIMING),
            Self::Fieldbus => (topics::PLANT_FIELDBUS, schema_names::FIELDBUS_CYCLE),
        };
        ChannelSpec { topic, schema_name }
    }
}

/// One per-cycle channel of a record type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChannelSpec {
    /// MCAP topic.
    pub topic: &'static str,
    /// ros2msg schema name.
    pub schema_name: &'static str,
}

/// MCAP `log_time` and `publish_time` of one message [ns].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MessageTimes {
    /// When the event the message describes happened / was recorded [ns].
    pub log_time_ns: u64,
    /// When the data was originally produced (e.g. the plant's stamp of a state) [ns].
    pub publish_time_ns: u64,
}

/// Walks the fields of one message. Implemented by the schema generator, the CDR encoder, the
/// CDR decoder and the field comparer.
///
/// Methods taking `&mut` values are recorded fields (the decoder writes them); `derived_*`
/// fields are written for the convenience of plotting tools and skipped on decoding.
pub trait FieldVisitor {
    /// The visitor's error.
    type Error;
    /// A `builtin_interfaces/Time` field holding `ns` nanoseconds (derived).
    fn derived_time(&mut self, name: &'static str, ns: u64) -> Result<(), Self::Error>;
    /// A derived `bool` field.
    fn derived_bool(&mut self, name: &'static str, v: bool) -> Result<(), Self::Error>;
    /// A derived `float64` field.
    fn derived_f64(&mut self, name: &'static str, v: f64) -> Result<(), Self::Error>;
    /// A `uint64` field.
    fn u64(&mut self, name: &'static str, v: &mut u64) -> Result<(), Self::Error>;
    /// An `int64` field.
    fn i64(&mut self, name: &'static str, v: &mut i64) -> Result<(), Self::Error>;
    /// A `uint32` field.
    fn u32(&mut self, name: &'static str, v: &mut u32) -> Result<(), Self::Error>;
    /// A `uint8` field.
    fn u8(&mut self, name: &'static str, v: &mut u8) -> Result<(), Self::Error>;
    /// A `bool` field.
    fn bool(&mut self, name: &'static str, v: &mut bool) -> Result<(), Self::Error>;
    /// A fixed-size `float64[v.len()]` field.
    fn f64s(&mut self, name: &'static str, v: &mut [f64]) -> Result<(), Self::Error>;
    /// A fixed-size `uint16[v.len()]` field.
    fn u16s(&mut self, name: &'static str, v: &mut [u16]) -> Result<(), Self::Error>;
    /// A fixed-size `int32[v.len()]` field.
    fn i32s(&mut self, name: &'static str, v: &mut [i32]) -> Result<(), Self::Error>;
    /// A `string` field of at most [`EVENT_TEXT_CAPACITY`] bytes stored in `buf[..len]`.
    fn text(
        &mut self,
        name: &'static str,
        buf: &mut [u8; EVENT_TEXT_CAPACITY],
        len: &mut u8,
    ) -> Result<(), Self::Error>;
    /// A `float64` field (encoded as a one-element array is: the same bytes).
    fn f64(&mut self, name: &'static str, v: &mut f64) -> Result<(), Self::Error> {
        self.f64s(name, std::slice::from_mut(v))
    }
    /// A `string` field of up to [`super::CHANGE_TEXT_CAPACITY`] bytes (off the real-time
    /// path).
    fn string(&mut self, name: &'static str, s: &mut String) -> Result<(), Self::Error>;
}

/// How the reader classifies the messages it found for one cycle number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Assembled {
    /// A complete cycle record.
    Cycle,
    /// The controller's final command (the `TORQUE_OFF` every run ends with), sent after the
    /// last slot: only its `/controller/torque_command` message.
    FinalCommand,
    /// Messages missing: left out (and counted) by the reader.
    Incomplete,
}

/// A per-cycle record type the writer and reader handle: its channels and their fields.
///
/// Implemented by [`ControllerCycleRecord`] and [`PlantCycleRecord`].
pub trait CycleRecord: Copy + Send + 'static {
    /// The process that writes this record.
    const ROLE: Role;
    /// Topic of the events of this process.
    const EVENTS_TOPIC: &'static str;
    /// Topic of the applied parameter changes of this process, if it has any.
    const CHANGES_TOPIC: Option<&'static str> = None;
    /// The channel enum of this record type.
    type Channel: Channel;
    /// The per-cycle channels, each carrying one message per record that [`Self::writes`] it,
    /// in file order (a channel's position here is its index in the writer's and reader's
    /// tables).
    const CHANNELS: &'static [Self::Channel];
    /// An all-zero record of the given layout.
    fn blank(layout: LogLayout) -> Self;
    /// The record's own layout (`dof`, `n_params` fields).
    fn layout(&self) -> LogLayout;
    /// Cycle / sequence number; MCAP `sequence` is its low 32 bits.
    fn cycle(&self) -> u64;
    /// Cycle numbers the producer skipped on purpose just before this record (a real-time
    /// loop's skipped slots); the reader does not count them as lost.
    fn skipped_before(&self) -> u64 {
        0
    }
    /// Whether this record has a message on `channel` (default: every channel). A record
    /// holds true values or is not written: e.g. a stale controller cycle sent no command.
    fn writes(&self, channel: Self::Channel) -> bool {
        let _ = channel;
        true
    }
    /// What the reader makes of a cycle whose messages on the channels of `mask` (bit `i`:
    /// `CHANNELS[i]`) were found and decoded into `self` (default: complete with every channel).
    fn assembled(&self, mask: u8) -> Assembled {
        if u32::from(mask) == (1u32 << Self::CHANNELS.len()) - 1 {
            Assembled::Cycle
        } else {
            Assembled::Incomplete
        }
    }
    /// MCAP times of the message on `channel`.
    fn message_times(&self, channel: Self::Channel) -> MessageTimes;
    /// Walks the fields of `channel` for the given layout.
    fn visit<V: FieldVisitor>(
        &mut self,
        channel: Self::Channel,
        layout: LogLayout,
        v: &mut V,
    ) -> Result<(), V::Error>;
}

impl CycleRecord for ControllerCycleRecord {
    const ROLE: Role = Role::Controller;
    const EVENTS_TOPIC: &'static str = topics::CONTROLLER_EVENTS;
    const CHANGES_TOPIC: Option<&'static str> = Some(topics::CONTROLLER_CHANGES);
    type Channel = ControllerChannel;
    const CHANNELS: &'static [ControllerChannel] = &[
        ControllerChannel::JointState,
        ControllerChannel::TorqueCommand,
        ControllerChannel::State,
        ControllerChannel::LoopTiming,
    ];

    fn blank(layout: LogLayout) -> Self {
        ControllerCycleRecord::zeroed(layout.dof, layout.n_params)
    }

    fn layout(&self) -> LogLayout {
        LogLayout {
            dof: self.dof as usize,
            n_params: self.n_params as usize,
        }
    }

    fn cycle(&self) -> u64 {
        self.cycle
    }

    fn skipped_before(&self) -> u64 {
        u64::from(self.skipped_before)
    }

    /// A stale cycle (no fresh state, nothing computed or sent) and the cycle a run stopped at
    /// (`FAULT`: it judged its input, the torque-off follows) have no torque_command and no
    /// state message; the final torque-off (`cycle_flags::FINAL_COMMAND`) has only its torque_command.
    fn writes(&self, channel: ControllerChannel) -> bool {
        use super::records::cycle_flags as f;
        match channel {
            ControllerChannel::TorqueCommand => self.flags & (f::STALE | f::FAULT) == 0,
            ControllerChannel::State => self.flags & (f::STALE | f::FAULT | f::FINAL_COMMAND) == 0,
            ControllerChannel::JointState | ControllerChannel::LoopTiming => {
                self.flags & f::FINAL_COMMAND == 0
            }
        }
    }

    fn assembled(&self, mask: u8) -> Assembled {
        use super::records::cycle_flags as f;
        const JS: u8 = 1 << 0;
        const TC: u8 = 1 << 1;
        const ST: u8 = 1 << 2;
        const LT: u8 = 1 << 3;
        match mask {
            m if m == JS | TC | ST | LT => Assembled::Cycle,
            m if m == JS | LT && self.flags & (f::STALE | f::FAULT) != 0 => Assembled::Cycle,
            TC if self.mode == crate::contract::CommandMode::TorqueOff.code() as u8 => {
                Assembled::FinalCommand
            }
            _ => Assembled::Incomplete,
        }
    }

    /// joint_state: logged at the wake-up that took it, published at the plant's stamp;
    /// torque_command, state: at the command's publish time; loop_timing: at the slot start.
    fn message_times(&self, channel: ControllerChannel) -> MessageTimes {
        let (log, publish) = match channel {
            ControllerChannel::JointState => (self.wake_ns, self.state_stamp_ns),
            ControllerChannel::TorqueCommand => (self.publish_ns, self.command_stamp_ns),
            ControllerChannel::State => (self.publish_ns, self.publish_ns),
            ControllerChannel::LoopTiming => (self.slot_start_ns, self.slot_start_ns),
        };
        MessageTimes {
            log_time_ns: log,
            publish_time_ns: publish,
        }
    }

    fn visit<V: FieldVisitor>(
        &mut self,
        channel: ControllerChannel,
        layout: LogLayout,
        v: &mut V,
    ) -> Result<(), V::Error> {
        let n = layout.dof.min(MAX_DOF);
        let p = layout.n_params.min(MAX_PARAMS);
        match channel {
            ControllerChannel::JointState => {
                v.derived_time("stamp", self.wake_ns)?;
                v.u64("cycle", &mut self.cycle)?;
                v.u64("state_seq", &mut self.state_seq)?;
                v.u64("state_stamp_ns", &mut self.state_stamp_ns)?;
                v.f64s("q", &mut self.q[..n])?;
                v.f64s("qd", &mut self.qd[..n])?;
                v.u32("status", self.state_status.bits_mut())
            }
            ControllerChannel::TorqueCommand => {
                v.derived_time("stamp", self.publish_ns)?;
                v.u64("cycle", &mut self.cycle)?;
                v.u64("command_seq", &mut self.command_seq)?;
                v.u64("answers_seq", &mut self.answers_seq)?;
                v.u64("stamp_ns", &mut self.command_stamp_ns)?;
                v.u8("mode", &mut self.mode)?;
                v.f64s("tau", &mut self.tau[..n])?;
                v.f64s("u_a", &mut self.u_a[..n])?;
                v.f64s("u_l", &mut self.u_l[..n])?;
                v.f64s("u_pd", &mut self.u_pd[..n])?;
                v.u32("saturated_mask", &mut self.saturated_mask)
            }
            ControllerChannel::State => {
                v.derived_time("stamp", self.publish_ns)?;
                v.u64("cycle", &mut self.cycle)?;
                v.f64s("q_d", &mut self.q_d[..n])?;
                v.f64s("qd_d", &mut self.qd_d[..n])?;
                v.f64s("qdd_d", &mut self.qdd_d[..n])?;
                v.f64s("error", &mut self.error[..n])?;
                v.f64s("s", &mut self.s[..n])?;
                v.f64s("theta_hat", &mut self.theta_hat[..p])
            }
            ControllerChannel::LoopTiming => {
                use super::records::cycle_flags as f;
                v.derived_time("stamp", self.slot_start_ns)?;
                v.u64("cycle", &mut self.cycle)?;
                v.u64("slot_start_ns", &mut self.slot_start_ns)?;
                v.u64("wake_ns", &mut self.wake_ns)?;
                v.u64("publish_ns", &mut self.publish_ns)?;
                v.i64("lateness_ns", &mut self.lateness_ns)?;
                v.u64("compute_ns", &mut self.compute_ns)?;
                v.u32("flags", &mut self.flags)?;
                v.u32("skipped_before", &mut self.skipped_before)?;
                v.derived_f64("lateness_us", self.lateness_ns as f64 / 1e3)?;
                v.derived_f64("compute_us", self.compute_ns as f64 / 1e3)?;
                v.derived_bool("late", self.flags & f::LATE != 0)?;
                v.derived_bool("deadline_miss", self.flags & f::DEADLINE_MISS != 0)?;
                v.derived_bool("stale", self.flags & f::STALE != 0)?;
                v.derived_bool("saturated", self.flags & f::SATURATED != 0)
            }
        }
    }
}

impl CycleRecord for PlantCycleRecord {
    const ROLE: Role = Role::Plant;
    const EVENTS_TOPIC: &'static str = topics::PLANT_EVENTS;
    type Channel = PlantChannel;
    const CHANNELS: &'static [PlantChannel] = &[
        PlantChannel::State,
        PlantChannel::Timing,
        PlantChannel::Fieldbus,
    ];

    fn blank(layout: LogLayout) -> Self {
        PlantCycleRecord::zeroed(layout.dof)
    }

    fn layout(&self) -> LogLayout {
        LogLayout {
            dof: self.dof as usize,
            n_params: 0,
        }
    }

    fn cycle(&self) -> u64 {
        self.seq
    }

    /// A drive without a fieldbus writes no `/plant/fieldbus` message.
    fn writes(&self, channel: PlantChannel) -> bool {
        channel != PlantChannel::Fieldbus || self.has_fieldbus
    }

    /// State and timing make a cycle; the timing's `fieldbus` flag says whether its fieldbus
    /// message belongs to it too.
    fn assembled(&self, mask: u8) -> Assembled {
        let needed = if self.has_fieldbus { 0b111 } else { 0b011 };
        if mask & needed == needed {
            Assembled::Cycle
        } else {
            Assembled::Incomplete
        }
    }

    /// Every channel is logged at the state's stamp; timing and fieldbus are published at the
    /// wake time.
    fn message_times(&self, channel: PlantChannel) -> MessageTimes {
        let publish = match channel {
            PlantChannel::State => self.stamp_ns,
            PlantChannel::Timing | PlantChannel::Fieldbus => self.wake_ns,
        };
        MessageTimes {
            log_time_ns: self.stamp_ns,
            publish_time_ns: publish,
        }
    }

    fn visit<V: FieldVisitor>(
        &mut self,
        channel: PlantChannel,
        layout: LogLayout,
        v: &mut V,
    ) -> Result<(), V::Error> {
        let n = layout.dof.min(MAX_DOF);
        match channel {
            PlantChannel::State => {
                v.derived_time("stamp", self.stamp_ns)?;
                v.u64("seq", &mut self.seq)?;
                v.f64s("q", &mut self.q[..n])?;
                v.f64s("qd", &mut self.qd[..n])?;
                v.f64s("tau_applied", &mut self.tau_applied[..n])?;
                v.u64("command_seq", &mut self.command_seq)?;
                v.u32("status", self.status.bits_mut())
            }
            PlantChannel::Timing => {
                v.derived_time("stamp", self.stamp_ns)?;
                v.u64("seq", &mut self.seq)?;
                v.u64("stamp_ns", &mut self.stamp_ns)?;
                v.u64("wake_ns", &mut self.wake_ns)?;
                v.i64("lateness_ns", &mut self.lateness_ns)?;
                v.bool("fresh_command", &mut self.fresh_command)?;
                v.u8("clock_mode", &mut self.clock_mode)?;
                v.derived_f64("lateness_us", self.lateness_ns as f64 / 1e3)?;
                v.bool("fieldbus", &mut self.has_fieldbus)
            }
            PlantChannel::Fieldbus => {
                let f = &mut self.fieldbus;
                v.derived_time("stamp", self.stamp_ns)?;
                v.u64("seq", &mut self.seq)?;
                v.u32("working_counter", &mut f.working_counter)?;
                v.u32("expected_working_counter", &mut f.expected_working_counter)?;
                v.u64("round_trip_ns", &mut f.round_trip_ns)?;
                v.u16s("controlword", &mut f.controlword[..n])?;
                v.i32s("target_torque", &mut f.target_torque[..n])?;
                v.u16s("statusword", &mut f.statusword[..n])?;
                v.u16s("error_code", &mut f.error_code[..n])?;
                v.i32s("position_counts", &mut f.position_counts[..n])?;
                v.i32s("velocity_counts_s", &mut f.velocity_counts_s[..n])?;
                v.i32s("torque_actual", &mut f.torque_actual[..n])?;
                v.u16s("al_status", &mut f.al_status[..n])
            }
        }
    }
}

/// Walks the fields of an event message.
pub(crate) fn visit_event<V: FieldVisitor>(e: &mut EventRecord, v: &mut V) -> Result<(), V::Error> {
    v.derived_time("stamp", e.stamp_ns)?;
    v.u64("stamp_ns", &mut e.stamp_ns)?;
    v.u64("cycle", &mut e.cycle)?;
    v.u32("code", &mut e.code)?;
    v.u8("severity", &mut e.severity)?;
    let (buf, len) = e.text_parts_mut();
    v.text("text", buf, len)
}

/// Walks the fields of a `/controller/changes` message.
pub(crate) fn visit_change<V: FieldVisitor>(
    c: &mut ChangeRecord,
    v: &mut V,
) -> Result<(), V::Error> {
    v.derived_time("stamp", c.stamp_ns)?;
    v.u64("stamp_ns", &mut c.stamp_ns)?;
    v.u64("cycle", &mut c.cycle)?;
    v.u64("change_id", &mut c.change_id)?;
    v.f64("t_s", &mut c.t_s)?;
    v.f64("switch_at_s", &mut c.switch_at_s)?;
    v.string("source", &mut c.source)?;
    v.string("key", &mut c.key)?;
    v.string("old_value", &mut c.old_value)?;
    v.string("new_value", &mut c.new_value)
}

/// The ros2msg schema text of `/controller/changes`.
pub fn change_schema_text() -> String {
    let mut s = SchemaText::default();
    let mut c = ChangeRecord::blank();
    let Ok(()) = visit_change(&mut c, &mut s);
    s.finish()
}

/// The separator ROS 2 uses between a message definition and its dependencies.
const DEPENDENCY_SEPARATOR: &str =
    "================================================================================";

/// Generates ros2msg schema text from a field walk.
#[derive(Default)]
struct SchemaText {
    text: String,
    uses_time: bool,
}

impl SchemaText {
    fn line(&mut self, ty: &str, name: &str) {
        self.text.push_str(ty);
        self.text.push(' ');
        self.text.push_str(name);
        self.text.push('\n');
    }

    fn finish(mut self) -> String {
        if self.uses_time {
            self.text.push_str(DEPENDENCY_SEPARATOR);
            self.text
                .push_str("\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n");
        }
        self.text
    }
}

impl FieldVisitor for SchemaText {
    type Error = std::convert::Infallible;
    fn derived_time(&mut self, name: &'static str, _: u64) -> Result<(), Self::Error> {
        self.uses_time = true;
        self.line("builtin_interfaces/Time", name);
        Ok(())
    }
    fn derived_bool(&mut self, name: &'static str, _: bool) -> Result<(), Self::Error> {
        self.line("bool", name);
        Ok(())
    }
    fn derived_f64(&mut self, name: &'static str, _: f64) -> Result<(), Self::Error> {
        self.line("float64", name);
        Ok(())
    }
    fn u64(&mut self, name: &'static str, _: &mut u64) -> Result<(), Self::Error> {
        self.line("uint64", name);
        Ok(())
    }
    fn i64(&mut self, name: &'static str, _: &mut i64) -> Result<(), Self::Error> {
        self.line("int64", name);
        Ok(())
    }
    fn u32(&mut self, name: &'static str, _: &mut u32) -> Result<(), Self::Error> {
        self.line("uint32", name);
        Ok(())
    }
    fn u8(&mut self, name: &'static str, _: &mut u8) -> Result<(), Self::Error> {
        self.line("uint8", name);
        Ok(())
    }
    fn bool(&mut self, name: &'static str, _: &mut bool) -> Result<(), Self::Error> {
        self.line("bool", name);
        Ok(())
    }
    fn f64s(&mut self, name: &'static str, v: &mut [f64]) -> Result<(), Self::Error> {
        self.line(&format!("float64[{}]", v.len()), name);
        Ok(())
    }
    fn u16s(&mut self, name: &'static str, v: &mut [u16]) -> Result<(), Self::Error> {
        self.line(&format!("uint16[{}]", v.len()), name);
        Ok(())
    }
    fn i32s(&mut self, name: &'static str, v: &mut [i32]) -> Result<(), Self::Error> {
        self.line(&format!("int32[{}]", v.len()), name);
        Ok(())
    }
    fn text(
        &mut self,
        name: &'static str,
        _: &mut [u8; EVENT_TEXT_CAPACITY],
        _: &mut u8,
    ) -> Result<(), Self::Error> {
        self.line("string", name);
        Ok(())
    }
    fn f64(&mut self, name: &'static str, _: &mut f64) -> Result<(), Self::Error> {
        self.line("float64", name);
        Ok(())
    }
    fn string(&mut self, name: &'static str, _: &mut String) -> Result<(), Self::Error> {
        self.line("string", name);
        Ok(())
    }
}

/// The ros2msg schema text of channel `channel` of `R` for `layout`.
pub fn cycle_schema_text<R: CycleRecord>(channel: R::Channel, layout: LogLayout) -> String {
    let mut s = SchemaText::default();
    let mut r = R::blank(layout);
    let Ok(()) = r.visit(channel, layout, &mut s);
    s.finish()
}

/// The ros2msg schema text of the events channels.
pub fn event_schema_text() -> String {
    let mut s = SchemaText::default();
    let mut e = EventRecord::new(0, 0, EventCode::Other, Severity::Info, "");
    let Ok(()) = visit_event(&mut e, &mut s);
    s.finish()
}

/// The first field in which two records differ bit for bit.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldDifference {
    /// Topic of the channel carrying the field.
    pub topic: &'static str,
    /// Field name as in the schema.
    pub field: &'static str,
    /// Element index for array fields (0 for scalars).
    pub index: usize,
    /// Bits of the value in the first record (`f64::to_bits` for floats).
    pub left_bits: u64,
    /// Bits of the value in the second record.
    pub right_bits: u64,
}

/// Collects the recorded (non-derived) fields of a message as `(name, index, bits)`.
struct FieldBits(Vec<(&'static str, usize, u64)>);

impl FieldVisitor for FieldBits {
    type Error = std::convert::Infallible;
    fn derived_time(&mut self, _: &'static str, _: u64) -> Result<(), Self::Error> {
        Ok(())
    }
    fn derived_bool(&mut self, _: &'static str, _: bool) -> Result<(), Self::Error> {
        Ok(())
    }
    fn derived_f64(&mut self, _: &'static str, _: f64) -> Result<(), Self::Error> {
        Ok(())
    }
    fn u64(&mut self, name: &'static str, v: &mut u64) -> Result<(), Self::Error> {
        self.0.push((name, 0, *v));
        Ok(())
    }
    fn i64(&mut self, name: &'static str, v: &mut i64) -> Result<(), Self::Error> {
        self.0.push((name, 0, *v as u64));
        Ok(())
    }
    fn u32(&mut self, name: &'static str, v: &mut u32) -> Result<(), Self::Error> {
        self.0.push((name, 0, u64::from(*v)));
        Ok(())
    }
    fn u8(&mut self, name: &'static str, v: &mut u8) -> Result<(), Self::Error> {
        self.0.push((name, 0, u64::from(*v)));
        Ok(())
    }
    fn bool(&mut self, name: &'static str, v: &mut bool) -> Result<(), Self::Error> {
        self.0.push((name, 0, u64::from(*v)));
        Ok(())
    }
    fn f64s(&mut self, name: &'static str, v: &mut [f64]) -> Result<(), Self::Error> {
        for (i, x) in v.iter().enumerate() {
            self.0.push((name, i, x.to_bits()));
        }
        Ok(())
    }
    fn u16s(&mut self, name: &'static str, v: &mut [u16]) -> Result<(), Self::Error> {
        for (i, x) in v.iter().enumerate() {
            self.0.push((name, i, u64::from(*x)));
        }
        Ok(())
    }
    fn i32s(&mut self, name: &'static str, v: &mut [i32]) -> Result<(), Self::Error> {
        for (i, x) in v.iter().enumerate() {
            self.0.push((name, i, *x as u64));
        }
        Ok(())
    }
    fn text(
        &mut self,
        name: &'static str,
        buf: &mut [u8; EVENT_TEXT_CAPACITY],
        len: &mut u8,
    ) -> Result<(), Self::Error> {
        self.0.push((name, 0, u64::from(*len)));
        for (i, b) in buf[..*len as usize].iter().enumerate() {
            self.0.push((name, i + 1, u64::from(*b)));
        }
        Ok(())
    }
    fn string(&mut self, name: &'static str, s: &mut String) -> Result<(), Self::Error> {
        self.0.push((name, 0, s.len() as u64));
        for (i, b) in s.bytes().enumerate() {
            self.0.push((name, i + 1, u64::from(b)));
        }
        Ok(())
    }
}

/// Compares every recorded field of two records bit for bit (floats by `to_bits`, so `-0.0`
/// differs from `0.0` and NaN payloads count), using the layout of `a`. Returns the first
/// difference in channel order, or `None` if they are identical.
pub fn first_difference<R: CycleRecord>(a: &R, b: &R) -> Option<FieldDifference> {
    let layout = a.layout();
    if layout != b.layout() {
        return Some(FieldDifference {
            topic: R::CHANNELS[0].spec().topic,
            field: "dof",
            index: 0,
            left_bits: layout.dof as u64,
            right_bits: b.layout().dof as u64,
        });
    }
    let (mut a, mut b) = (*a, *b);
    for &channel in R::CHANNELS {
        let spec = channel.spec();
        let mut fa = FieldBits(Vec::new());
        let mut fb = FieldBits(Vec::new());
        let Ok(()) = a.visit(channel, layout, &mut fa);
        let Ok(()) = b.visit(channel, layout, &mut fb);
        for (x, y) in fa.0.iter().zip(fb.0.iter()) {
            if x.2 != y.2 {
                return Some(FieldDifference {
                    topic: spec.topic,
                    field: x.0,
                    index: x.1,
                    left_bits: x.2,
                    right_bits: y.2,
                });
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_text_uses_fixed_arrays_of_the_run_dof() {
        let layout = LogLayout::new(2, 5).unwrap();
        let s = cycle_schema_text::<ControllerCycleRecord>(ControllerChannel::State, layout);
        assert!(s.starts_with("builtin_interfaces/Time stamp\nuint64 cycle\n"));
        assert!(s.contains("float64[2] error\n"));
        assert!(s.contains("float64[5] theta_hat\n"));
        assert!(s.ends_with("MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"));
        let e = event_schema_text();
        assert!(e.contains("string text\n"));
    }

    #[test]
    fn first_difference_names_the_field_and_element() {
        let mut a = ControllerCycleRecord::zeroed(2, 5);
        let mut b = a;
        assert_eq!(first_difference(&a, &b), None);
        b.tau[1] = f64::from_bits(1);
        let d = first_difference(&a, &b).unwrap();
        assert_eq!(
            (d.topic, d.field, d.index),
            (topics::CONTROLLER_TORQUE_COMMAND, "tau", 1)
        );
        a.tau[1] = -0.0;
        b.tau[1] = 0.0;
        assert!(first_difference(&a, &b).is_some());
    }

    #[test]
    fn layouts_outside_the_capacities_are_refused() {
        assert!(LogLayout::new(0, 0).is_none());
        assert!(LogLayout::new(MAX_DOF + 1, 0).is_none());
        assert!(LogLayout::new(2, MAX_PARAMS + 1).is_none());
        assert!(LogLayout::new(MAX_DOF, MAX_PARAMS).is_some());
    }
}
