//! The recording side's tap: the writer thread offers every message it has encoded (channel,
//! log time, CDR payload) to a [`MessageTap`], the live view's feed ([`crate::live`]). The tap
//! runs on the writer thread, after the ring, never on the loop thread; it must not block.
//! [`tap_channels`] describes the channels with the same topics, schema names, ros2msg schema
//! text and encodings as the MCAP files, so a live client and a log reader decode the same
//! bytes with the same schemas.

use super::records::EventRecord;
use super::schema::Channel as _;
use super::schema::{
    change_schema_text, cycle_schema_text, event_schema_text, schema_names, CycleRecord, LogLayout,
    MESSAGE_ENCODING, SCHEMA_ENCODING,
};

/// One channel as the tap sees it: index `i` of [`tap_channels`] is the `channel` argument of
/// [`MessageTap::wants`] and [`MessageTap::offer`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TapChannel {
    /// Topic, as in the MCAP file.
    pub topic: &'static str,
    /// ros2msg schema name (`halc_msgs/msg/...`).
    pub schema_name: &'static str,
    /// ros2msg schema text for the run's dof (the MCAP schema record's data).
    pub schema_text: String,
    /// Message encoding ([`MESSAGE_ENCODING`], `cdr`).
    pub message_encoding: &'static str,
    /// Schema encoding ([`SCHEMA_ENCODING`], `ros2msg`).
    pub schema_encoding: &'static str,
}

/// The channels of a log of record type `R` and `layout`, in the writer's order: the per-cycle
/// channels of `R::CHANNELS`, then the events channel (index `R::CHANNELS.len()`), then, for a
/// record type with `R::CHANGES_TOPIC`, the changes channel (index `R::CHANNELS.len() + 1`).
pub fn tap_channels<R: CycleRecord>(layout: LogLayout) -> Vec<TapChannel> {
    let mut channels: Vec<TapChannel> = R::CHANNELS
        .iter()
        .map(|&c| {
            let spec = c.spec();
            TapChannel {
                topic: spec.topic,
                schema_name: spec.schema_name,
                schema_text: cycle_schema_text::<R>(c, layout),
                message_encoding: MESSAGE_ENCODING,
                schema_encoding: SCHEMA_ENCODING,
            }
        })
        .collect();
    channels.push(TapChannel {
        topic: R::EVENTS_TOPIC,
        schema_name: schema_names::EVENT,
        schema_text: event_schema_text(),
        message_encoding: MESSAGE_ENCODING,
        schema_encoding: SCHEMA_ENCODING,
    });
    if let Some(topic) = R::CHANGES_TOPIC {
        channels.push(TapChannel {
            topic,
            schema_name: schema_names::CHANGE,
            schema_text: change_schema_text(),
            message_encoding: MESSAGE_ENCODING,
            schema_encoding: SCHEMA_ENCODING,
        });
    }
    channels
}

/// Where the writer thread hands encoded messages besides the file. Called on the writer
/// thread; neither method may block (a slow consumer drops, it never slows the writer).
pub trait MessageTap: Send {
    /// Whether the tap takes a message of `channel` logged at `log_time_ns` [ns] now (someone
    /// subscribed, not rate-limited). When it says no and no file is written, the writer does
    /// not even encode the message.
    fn wants(&mut self, channel: usize, log_time_ns: u64) -> bool;
    /// One encoded message (CDR with its encapsulation header), after `wants` said yes.
    fn offer(&mut self, channel: usize, log_time_ns: u64, payload: &[u8]);
    /// A rare event (start, fault, stop), offered besides its message on the events channel,
    /// e.g. for a notification. The default ignores it.
    fn event(&mut self, event: &EventRecord) {
        let _ = event;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{topics, ControllerCycleRecord, PlantCycleRecord};

    #[test]
    fn the_tap_channels_are_the_log_channels_then_the_events() {
        let layout = LogLayout::new(2, 5).unwrap();
        let c = tap_channels::<ControllerCycleRecord>(layout);
        let topics: Vec<_> = c.iter().map(|c| c.topic).collect();
        assert_eq!(
            topics,
            [
                topics::CONTROLLER_JOINT_STATE,
                topics::CONTROLLER_TORQUE_COMMAND,
                topics::CONTROLLER_STATE,
                topics::CONTROLLER_LOOP_TIMING,
                topics::CONTROLLER_EVENTS,
                topics::CONTROLLER_CHANGES
            ]
        );
        assert!(
            c[0].schema_text.contains("float64[2] q"),
            "{}",
            c[0].schema_text
        );
        assert!(c
            .iter()
            .all(|c| c.message_encoding == "cdr" && c.schema_encoding == "ros2msg"));
        let p = tap_channels::<PlantCycleRecord>(LogLayout::new(7, 0).unwrap());
        assert_eq!(c[5].schema_name, "halc_msgs/msg/ParameterChange");
        assert_eq!(p.len(), 4, "the plant has no changes channel");
        assert_eq!(p[2].topic, topics::PLANT_FIELDBUS);
        assert!(p[2].schema_text.contains("uint16[7] statusword"));
        assert_eq!(p[3].topic, topics::PLANT_EVENTS);
    }
}
