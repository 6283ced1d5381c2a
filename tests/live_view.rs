//! The live view against real processes, with a WebSocket client written here against the
//! Foxglove WebSocket protocol (`tungstenite` as a client, none of halc's server code): it
//! negotiates `foxglove.websocket.v1` (the `@foxglove/ws-protocol` client library's, used by
//! Lichtblick) or `foxglove.sdk.v1` (the Foxglove SDK's), reads `serverInfo` and `advertise`,
//! subscribes to every channel and decodes the binary *Message Data* frames.
//!
//! What it shows: during a real-time 1 kHz `halc launch` (not `--fast`) both kinds of client
//! receive every channel of the logs with the logs' schemas and the logs' exact bytes, in
//! sequence, with every message they miss counted as a drop; a client that stalls for 2 s and
//! then vanishes leaves the loop's accounting, both logs and the exit code as they are; the
//! view works with recording off and in a `--fast` run; bad `[live]` settings and a busy port
//! are refused before the loop starts.
//!
//! The real-time runs take [`timing_lock`] and tolerate host stalls of up to 400 ms (as
//! `loop_jitter.rs` does): they check accounting and sequence, and only a loose lateness bound.

use std::collections::HashMap;
use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use halc::config::Config;
use halc::record::{
    decode_cycle, ControllerChannel, ControllerCycleRecord, CycleRecord, LogLayout, LogReader,
    PlantChannel, PlantCycleRecord,
};
use serde_json::{json, Value};
use tungstenite::client::IntoClientRequest as _;
use tungstenite::http::HeaderValue;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

use crate::support::*;

pub(crate) const WS_V1: &str = "foxglove.websocket.v1";
const SDK_V1: &str = "foxglove.sdk.v1";

const CONTROLLER_TOPICS: [&str; 6] = [
    "/controller/joint_state",
    "/controller/torque_command",
    "/controller/state",
    "/controller/loop_timing",
    "/controller/events",
    "/controller/changes",
];
// `/plant/fieldbus` is advertised by every drive (messages only from a fieldbus drive).
const PLANT_TOPICS: [&str; 4] = [
    "/plant/state",
    "/plant/timing",
    "/plant/fieldbus",
    "/plant/events",
];

/// A loopback port whose next port is free too (the controller's and the plant's).
pub(crate) fn free_port_pair() -> u16 {
    for _ in 0..200 {
        let first = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = first.local_addr().unwrap().port();
        if port < u16::MAX && TcpListener::bind(("127.0.0.1", port + 1)).is_ok() {
            return port;
        }
    }
    panic!("no two consecutive free ports");
}

/// The paper's arm at 1 kHz in real time, tolerant of host stalls up to 400 ms, with the live
/// view on at `port` (the plant on `port + 1`).
pub(crate) fn live_config(
    dir: &Path,
    robot: &str,
    port: u16,
    duration_s: f64,
) -> std::path::PathBuf {
    write_config(dir, "cfg", robot, |c: &mut Config| {
        c.run.duration_s = duration_s;
        c.control_loop.max_consecutive_misses = 400;
        c.control_loop.state_timeout_cycles = 400;
        c.plant.watchdog_ms = 400;
        c.live.enabled = true;
        c.live.address = format!("127.0.0.1:{port}").parse().unwrap();
    })
}

/// One advertised channel.
#[derive(Debug, Clone)]
pub(crate) struct Advertised {
    pub(crate) id: u32,
    topic: String,
    encoding: String,
    schema_name: String,
    schema: String,
    schema_encoding: String,
}

/// One Message Data frame.
#[derive(Debug, Clone)]
pub(crate) struct Data {
    pub(crate) subscription: u32,
    pub(crate) log_time_ns: u64,
    pub(crate) payload: Vec<u8>,
}

/// A protocol client.
pub(crate) struct Client {
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    pub(crate) server_info: Value,
    channels: Vec<Advertised>,
    pub(crate) statuses: Vec<Value>,
    /// `parameterValues` messages, in order.
    pub(crate) parameter_values: Vec<Value>,
    /// Channels unadvertised (when the run ended).
    unadvertised: usize,
}

fn ws_request(port: u16, subprotocol: &str) -> tungstenite::handshake::client::Request {
    let mut request = format!("ws://127.0.0.1:{port}/")
        .into_client_request()
        .unwrap();
    request.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        HeaderValue::from_str(subprotocol).unwrap(),
    );
    request
}

fn is_timeout(e: &tungstenite::Error) -> bool {
    matches!(e, tungstenite::Error::Io(io)
        if matches!(io.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut))
}

impl Client {
    /// Connects (retrying while the server is not up yet, for at most `within`) with
    /// `subprotocol`, and reads `serverInfo` and `advertise`.
    pub(crate) fn connect(port: u16, subprotocol: &str, within: Duration) -> Client {
        let start = Instant::now();
        let (mut ws, response) = loop {
            match tungstenite::connect(ws_request(port, subprotocol)) {
                Ok(ok) => break ok,
                Err(e) if start.elapsed() < within => {
                    let _ = e;
                    std::thread::sleep(Duration::from_millis(50));
                }
                Err(e) => panic!("cannot connect to port {port} within {within:?}: {e}"),
            }
        };
        assert_eq!(
            response.headers().get("sec-websocket-protocol").unwrap(),
            subprotocol,
            "the server answers with the subprotocol offered"
        );
        if let MaybeTlsStream::Plain(s) = ws.get_mut() {
            s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
        }
        let mut client = Client {
            ws,
            server_info: Value::Null,
            channels: Vec::new(),
            statuses: Vec::new(),
            parameter_values: Vec::new(),
            unadvertised: 0,
        };
        let deadline = Instant::now() + Duration::from_secs(10);
        while client.channels.is_empty() {
            assert!(Instant::now() < deadline, "no serverInfo + advertise");
            match client.ws.read() {
                Ok(Message::Text(text)) => client.on_text(text.as_str()),
                Ok(_) => {}
                Err(e) if is_timeout(&e) => {}
                Err(e) => panic!("reading serverInfo / advertise: {e}"),
            }
        }
        assert_eq!(client.server_info["op"], "serverInfo", "serverInfo first");
        client
    }

    fn on_text(&mut self, text: &str) {
        let v: Value = serde_json::from_str(text).unwrap();
        match v["op"].as_str().unwrap() {
            "serverInfo" => self.server_info = v,
            "advertise" => {
                for c in v["channels"].as_array().unwrap() {
                    let s = |k: &str| c[k].as_str().unwrap().to_owned();
                    self.channels.push(Advertised {
                        id: c["id"].as_u64().unwrap() as u32,
                        topic: s("topic"),
                        encoding: s("encoding"),
                        schema_name: s("schemaName"),
                        schema: s("schema"),
                        schema_encoding: s("schemaEncoding"),
                    });
                }
            }
            "status" => self.statuses.push(v),
            "parameterValues" => self.parameter_values.push(v),
            "unadvertise" => self.unadvertised = v["channelIds"].as_array().unwrap().len(),
            other => panic!("unexpected op {other}: {text}"),
        }
    }

    /// Subscribes to every advertised channel; subscription id = channel id + 100.
    pub(crate) fn subscribe_all(&mut self) {
        let subs: Vec<Value> = self
            .channels
            .iter()
            .map(|c| json!({ "id": c.id + 100, "channelId": c.id }))
            .collect();
        self.send(json!({ "op": "subscribe", "subscriptions": subs }));
    }

    pub(crate) fn send(&mut self, v: Value) {
        self.ws.send(Message::Text(v.to_string().into())).unwrap();
    }

    /// Reads for `wall` (or until the server closes the connection).
    pub(crate) fn read_for(&mut self, wall: Duration) -> Vec<Data> {
        let mut out = Vec::new();
        self.read_until(wall, &mut out, |_| false);
        out
    }

    /// Reads (the binary frames into `out`) until `done` says so, the server closes the
    /// connection or `wall` has passed; returns whether `done` said so.
    pub(crate) fn read_until(
        &mut self,
        wall: Duration,
        out: &mut Vec<Data>,
        done: impl Fn(&Client) -> bool,
    ) -> bool {
        let end = Instant::now() + wall;
        while Instant::now() < end {
            if done(self) {
                return true;
            }
            match self.ws.read() {
                Ok(Message::Binary(b)) => {
                    assert_eq!(b[0], 0x01, "Message Data opcode");
                    out.push(Data {
                        subscription: u32::from_le_bytes(b[1..5].try_into().unwrap()),
                        log_time_ns: u64::from_le_bytes(b[5..13].try_into().unwrap()),
                        payload: b[13..].to_vec(),
                    });
                }
                Ok(Message::Text(text)) => self.on_text(text.as_str()),
                Ok(_) => {}
                Err(e) if is_timeout(&e) => {}
                Err(_) => break, // closed at the end of the run
            }
        }
        done(self)
    }

    pub(crate) fn channel(&self, topic: &str) -> &Advertised {
        self.channels
            .iter()
            .find(|c| c.topic == topic)
            .unwrap_or_else(|| panic!("{topic} not advertised: {:?}", self.channels))
    }

    pub(crate) fn of(&self, data: &[Data], topic: &str) -> Vec<Data> {
        let sub = self.channel(topic).id + 100;
        data.iter()
            .filter(|d| d.subscription == sub)
            .cloned()
            .collect()
    }
}

/// The loop-timing records of a client's messages, decoded with the log's decoder.
fn loop_timings(data: &[Data], layout: LogLayout) -> Vec<ControllerCycleRecord> {
    data.iter()
        .map(|d| {
            let mut r = ControllerCycleRecord::blank(layout);
            decode_cycle(&mut r, ControllerChannel::LoopTiming, layout, &d.payload)
                .unwrap_or_else(|e| panic!("a loop_timing payload does not decode: {e}"));
            r
        })
        .collect()
}

/// Asserts the records are in sequence and returns how many loop slots between the first and
/// the last are missing from them (neither received nor counted as skipped by the loop).
fn missing_in_sequence(records: &[ControllerCycleRecord]) -> u64 {
    let mut missing = 0;
    for w in records.windows(2) {
        assert!(
            w[1].cycle > w[0].cycle,
            "out of sequence: {} then {}",
            w[0].cycle,
            w[1].cycle
        );
        missing += w[1].cycle - w[0].cycle - 1 - u64::from(w[1].skipped_before);
    }
    missing
}

pub(crate) fn spawn_halc(args: &[&str], cfg: &Path, out_dir: &Path) -> Child {
    let mut cmd = halc();
    cmd.args(args)
        .arg("--config")
        .arg(cfg)
        .arg("--out-dir")
        .arg(out_dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    cmd.spawn().expect("spawn halc")
}

/// The controller log of a completed run: complete, one record per cycle run, cycle numbers
/// advancing by exactly `1 + skipped_before`, as many skips as the summary counts.
fn assert_complete_accounting(json: &Value, log: &Path) {
    let cycles = json["timing"]["cycles"].as_u64().unwrap();
    let skipped = json["timing"]["skipped"].as_u64().unwrap();
    let reader = LogReader::open(log).unwrap();
    assert!(reader.report().complete, "{:?}", reader.report().warnings);
    assert!(
        reader.report().gaps.is_empty(),
        "{:?}",
        reader.report().gaps
    );
    let records: Vec<ControllerCycleRecord> = reader.controller_cycles().unwrap();
    assert_eq!(
        records.len() as u64,
        cycles,
        "one logged record per cycle run"
    );
    assert_eq!(records.first().map(|r| r.cycle), Some(0));
    let mut logged_skips = 0;
    for w in records.windows(2) {
        assert_eq!(
            w[1].cycle,
            w[0].cycle + 1 + u64::from(w[1].skipped_before),
            "every slot run or counted as skipped"
        );
        logged_skips += u64::from(w[1].skipped_before);
    }
    assert_eq!(logged_skips, skipped, "the log counts the summary's skips");
    let final_info = reader.final_info().expect("halc.final");
    assert_eq!(final_info.cycles_written, cycles);
    let summary: Value =
        serde_json::from_str(final_info.summary_json.as_deref().expect("summary")).unwrap();
    assert!(
        summary["live"]["clients"].is_array(),
        "the log's summary carries the live view's figures: {}",
        summary["live"]
    );
}

/// Every live message of `topic` is a message of the log, byte for byte (same log time), and
/// the advertised schema is the log's.
pub(crate) fn assert_same_bytes_as_the_log(log: &Path, advertised: &Advertised, live: &[Data]) {
    let bytes = std::fs::read(log).unwrap();
    let mut by_time: HashMap<u64, Vec<u8>> = HashMap::new();
    let mut schema_checked = false;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != advertised.topic {
            continue;
        }
        if !schema_checked {
            let schema = m.channel.schema.as_ref().expect("schema");
            assert_eq!(schema.name, advertised.schema_name);
            assert_eq!(schema.encoding, advertised.schema_encoding);
            assert_eq!(
                std::str::from_utf8(&schema.data).unwrap(),
                advertised.schema
            );
            assert_eq!(m.channel.message_encoding, advertised.encoding);
            schema_checked = true;
        }
        by_time.insert(m.log_time, m.data.into_owned());
    }
    assert!(schema_checked, "{} is not in the log", advertised.topic);
    for d in live {
        let logged = by_time.get(&d.log_time_ns).unwrap_or_else(|| {
            panic!(
                "{}: a live message at {} ns is not in the log",
                advertised.topic, d.log_time_ns
            )
        });
        assert_eq!(logged, &d.payload, "{}: bytes differ", advertised.topic);
    }
}

fn client_stats<'a>(json: &'a Value, subprotocol: &str) -> Vec<&'a Value> {
    json["live"]["clients"]
        .as_array()
        .unwrap_or_else(|| panic!("no live figures: {json}"))
        .iter()
        .filter(|c| c["subprotocol"] == subprotocol)
        .collect()
}

#[test]
fn clients_of_both_subprotocols_watch_a_real_time_launch_with_the_logs_channels_and_bytes() {
    let _timing = timing_lock();
    let dir = tempfile::tempdir().unwrap();
    let port = free_port_pair();
    let cfg = live_config(dir.path(), &unique_robot("live"), port, 8.0);
    let launch = spawn_halc(
        &["launch", "--json", "--log-name", "live"],
        &cfg,
        dir.path(),
    );

    let mut lichtblick = Client::connect(port, WS_V1, Duration::from_secs(30));
    let mut foxglove = Client::connect(port, SDK_V1, Duration::from_secs(5));
    let mut plant = Client::connect(port + 1, WS_V1, Duration::from_secs(5));
    for c in [&lichtblick, &foxglove] {
        let topics: Vec<&str> = c.channels.iter().map(|c| c.topic.as_str()).collect();
        assert_eq!(topics, CONTROLLER_TOPICS);
        assert!(c.channels.iter().all(|c| c.encoding == "cdr"
            && c.schema_encoding == "ros2msg"
            && c.schema_name.starts_with("halc_msgs/msg/")));
        assert_eq!(
            c.server_info["capabilities"],
            json!(["parameters", "parametersSubscribe"]),
            "the controller's parameter panel"
        );
    }
    let plant_topics: Vec<&str> = plant.channels.iter().map(|c| c.topic.as_str()).collect();
    assert_eq!(plant_topics, PLANT_TOPICS);
    // A client that offers neither subprotocol is refused with a 400.
    match tungstenite::connect(ws_request(port, "foxglove.websocket.v2")) {
        Err(tungstenite::Error::Http(response)) => assert_eq!(response.status(), 400),
        other => panic!("expected a 400, got {:?}", other.map(|_| ())),
    }

    for c in [&mut lichtblick, &mut foxglove, &mut plant] {
        c.subscribe_all();
    }
    let read = Duration::from_secs(3);
    let (data_l, data_f, data_p) = std::thread::scope(|s| {
        let f = s.spawn(|| foxglove.read_for(read));
        let p = s.spawn(|| plant.read_for(read));
        let l = lichtblick.read_for(read);
        (l, f.join().unwrap(), p.join().unwrap())
    });
    // They stay connected, unread, until the run ends: stalled clients from now on.
    let (lichtblick, foxglove, plant) = (&lichtblick, &foxglove, &plant);
    let out = wait_output(launch, Duration::from_secs(90));
    assert_exit(&out, 0);
    let json = json_stdout(&out);
    assert_eq!(json["stop"]["kind"], "completed", "{}", json["stop"]);
    assert_eq!(json["record_drops"], 0);
    assert_eq!(
        json["live"]["refused"], 1,
        "the v2 client: {}",
        json["live"]
    );

    let layout = LogLayout::new(2, 5).unwrap();
    let controller_log = dir.path().join("live-controller.mcap");
    for (name, client, data) in [(WS_V1, lichtblick, &data_l), (SDK_V1, foxglove, &data_f)] {
        let timing = client.of(data, "/controller/loop_timing");
        let records = loop_timings(&timing, layout);
        let missing = missing_in_sequence(&records);
        let stats = client_stats(&json, name);
        assert_eq!(stats.len(), 1, "{}", json["live"]);
        let dropped = stats[0]["dropped"].as_u64().unwrap()
            + json["live"]["handoff_dropped"].as_u64().unwrap();
        println!(
            "{name}: {} messages in {read:?} ({:.0}/s), {} loop timings, {missing} missing, \
             {dropped} dropped, stats {}",
            data.len(),
            data.len() as f64 / read.as_secs_f64(),
            records.len(),
            stats[0]
        );
        assert!(
            records.len() >= 1000,
            "{name}: only {} loop timings in 3 s",
            records.len()
        );
        assert!(
            missing <= dropped,
            "{name}: {missing} loop timings missing but only {dropped} drops counted"
        );
        assert_eq!(stats[0]["subscriptions"], 6);
        assert!(stats[0]["sent"].as_u64().unwrap() >= data.len() as u64);
        for topic in &CONTROLLER_TOPICS[..4] {
            let of_topic = client.of(data, topic);
            assert!(of_topic.len() >= 500, "{name} {topic}: {}", of_topic.len());
            for w in of_topic.windows(2) {
                assert!(
                    w[1].log_time_ns >= w[0].log_time_ns,
                    "{topic}: log time goes back"
                );
            }
            assert_same_bytes_as_the_log(&controller_log, client.channel(topic), &of_topic);
        }
    }
    // The plant's view: its states in sequence, its bytes those of its log.
    let states = plant.of(&data_p, "/plant/state");
    assert!(states.len() >= 1000, "plant states: {}", states.len());
    let plant_layout = LogLayout::new(2, 0).unwrap();
    let seqs: Vec<u64> = states
        .iter()
        .map(|d| {
            let mut r = PlantCycleRecord::blank(plant_layout);
            decode_cycle(&mut r, PlantChannel::State, plant_layout, &d.payload).unwrap();
            r.seq
        })
        .collect();
    assert!(
        seqs.windows(2).all(|w| w[1] > w[0]),
        "plant states in sequence"
    );
    assert_same_bytes_as_the_log(
        &dir.path().join("live-plant.mcap"),
        plant.channel("/plant/state"),
        &states,
    );
    assert_complete_accounting(&json, &controller_log);
}

#[test]
fn a_client_that_stalls_for_2_s_then_vanishes_changes_nothing_in_the_loop_the_logs_or_the_exit_code(
) {
    let _timing = timing_lock();
    let dir = tempfile::tempdir().unwrap();
    let port = free_port_pair();
    let cfg = live_config(dir.path(), &unique_robot("live-stall"), port, 7.0);
    // A short queue, so that the stall overflows it whatever the socket buffers hold.
    let mut config = Config::load(&cfg).unwrap();
    config.live.queue_len = 256;
    std::fs::write(&cfg, config.to_toml_string().unwrap()).unwrap();
    let launch = spawn_halc(
        &["launch", "--json", "--log-name", "stall"],
        &cfg,
        dir.path(),
    );

    let mut reader = Client::connect(port, WS_V1, Duration::from_secs(30));
    let mut staller = Client::connect(port, SDK_V1, Duration::from_secs(5));
    reader.subscribe_all();
    staller.subscribe_all();
    let (data, ()) = std::thread::scope(|s| {
        let r = s.spawn(|| reader.read_for(Duration::from_secs(30)));
        // Stall: read nothing for 2 s, then vanish without a close handshake.
        std::thread::sleep(Duration::from_secs(2));
        drop(staller);
        (r.join().unwrap(), ())
    });
    let out = wait_output(launch, Duration::from_secs(90));
    assert_exit(&out, 0);
    let json = json_stdout(&out);
    assert_eq!(json["stop"]["kind"], "completed", "{}", json["stop"]);
    assert_eq!(json["record_drops"], 0);
    assert_eq!(json["plant_exit_code"], 0);
    let lateness_p50 = json["timing"]["lateness_us"]["p50"].as_f64().unwrap();
    assert!(lateness_p50 < 250.0, "median lateness {lateness_p50} us");
    assert_complete_accounting(&json, &dir.path().join("stall-controller.mcap"));
    let plant_log = LogReader::open(dir.path().join("stall-plant.mcap")).unwrap();
    assert!(
        plant_log.report().complete,
        "{:?}",
        plant_log.report().warnings
    );

    let stalled = client_stats(&json, SDK_V1);
    let stalled = stalled[0];
    println!("stalled client: {stalled}; live: {}", json["live"]);
    assert_eq!(stalled["connected"], false);
    assert!(
        stalled["dropped"].as_u64().unwrap() > 0,
        "a 2 s stall overflows a 256-message queue: {stalled}"
    );
    // The reading client went on in sequence, its losses counted.
    let layout = LogLayout::new(2, 5).unwrap();
    let records = loop_timings(&reader.of(&data, "/controller/loop_timing"), layout);
    let missing = missing_in_sequence(&records);
    let reading = client_stats(&json, WS_V1)[0];
    let dropped =
        reading["dropped"].as_u64().unwrap() + json["live"]["handoff_dropped"].as_u64().unwrap();
    assert!(missing <= dropped, "{missing} missing, {dropped} dropped");
    let cycles = json["timing"]["cycles"].as_u64().unwrap();
    assert!(
        records.len() as u64 >= cycles / 2,
        "the reader saw {} of {cycles} loop timings",
        records.len()
    );
}

#[test]
fn the_live_view_works_with_recording_off() {
    let _timing = timing_lock();
    let dir = tempfile::tempdir().unwrap();
    let port = free_port_pair();
    let mut cfg = live_config(dir.path(), &unique_robot("live-norec"), port, 4.0);
    let mut config = Config::load(&cfg).unwrap();
    config.live.enabled = false; // switched on by --live below
    config.live.max_rate_hz = [("/controller/state".to_owned(), 50.0)].into();
    cfg = dir.path().join("off.toml");
    std::fs::write(&cfg, config.to_toml_string().unwrap()).unwrap();
    let address = format!("127.0.0.1:{port}");
    let launch = spawn_halc(
        &[
            "launch",
            "--json",
            "--no-record",
            "--log-name",
            "norec",
            "--live",
            &address,
        ],
        &cfg,
        dir.path(),
    );
    let mut client = Client::connect(port, WS_V1, Duration::from_secs(30));
    client.subscribe_all();
    let data = client.read_for(Duration::from_secs(30));
    let out = wait_output(launch, Duration::from_secs(60));
    assert_exit(&out, 0);
    let json = json_stdout(&out);
    assert_eq!(json["stop"]["kind"], "completed");
    let records = loop_timings(
        &client.of(&data, "/controller/loop_timing"),
        LogLayout::new(2, 5).unwrap(),
    );
    assert!(records.len() >= 1000, "{} loop timings", records.len());
    missing_in_sequence(&records);
    // The rate limit thins /controller/state to 50 Hz of log time; the other channels are whole.
    let states = client.of(&data, "/controller/state");
    let span_s = (states.last().unwrap().log_time_ns - states[0].log_time_ns) as f64 * 1e-9;
    assert!(
        states.len() >= 50 && states.len() as f64 <= 50.0 * span_s + 2.0,
        "{} states in {span_s:.2} s",
        states.len()
    );
    assert!(states
        .windows(2)
        .all(|w| w[1].log_time_ns - w[0].log_time_ns >= 20_000_000));
    assert!(json["live"]["rate_limited"].as_u64().unwrap() > 0);
    // The run's stop reached the view (events are drained after the loop).
    assert!(
        !client.of(&data, "/controller/events").is_empty(),
        "no events"
    );
    assert_eq!(
        client.unadvertised, 6,
        "the channels are unadvertised at the end"
    );
    // ... and each event came as a status notification too.
    assert!(
        client
            .statuses
            .iter()
            .any(|s| s["message"].as_str().unwrap().contains("torque-off sent")),
        "{:?}",
        client.statuses
    );
    let files: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".mcap"))
        .collect();
    assert!(files.is_empty(), "recording off writes no log: {files:?}");
    // The plant served its view on the next port (it got live.enabled from the resolved config).
    assert_eq!(
        Config::load(&dir.path().join("norec.toml"))
            .unwrap()
            .live
            .plant_address(),
        format!("127.0.0.1:{}", port + 1).parse().unwrap()
    );
}

#[test]
fn the_live_view_follows_a_fast_run() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port_pair();
    let robot = unique_robot("live-fast");
    let cfg = live_config(dir.path(), &robot, port, 30.0);
    let address = format!("127.0.0.1:{port}");
    // The controller first: it binds at once, so the client's connection waits in the listen
    // backlog until the run starts.
    let run = spawn_halc(
        &[
            "run",
            "--fast",
            "--json",
            "--log-name",
            "fast",
            "--live",
            &address,
        ],
        &cfg,
        dir.path(),
    );
    let mut tcp_up = false;
    for _ in 0..200 {
        if TcpStream::connect(("127.0.0.1", port)).is_ok() {
            tcp_up = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(25));
    }
    assert!(tcp_up, "the controller did not bind {address}");
    let mut plant = Command::new(plant_sim_path())
        .arg("--config")
        .arg(&cfg)
        .args(["--no-record", "--exit-with-controller"])
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .spawn()
        .unwrap();
    let mut client = Client::connect(port, WS_V1, Duration::from_secs(30));
    client.subscribe_all();
    let data = client.read_for(Duration::from_secs(60));
    let out = wait_output(run, Duration::from_secs(90));
    signal(&plant, libc::SIGTERM);
    let _ = wait_status(&mut plant, Duration::from_secs(10));
    assert_exit(&out, 0);
    let json = json_stdout(&out);
    assert_eq!(json["stop"]["kind"], "completed");
    let records = loop_timings(
        &client.of(&data, "/controller/loop_timing"),
        LogLayout::new(2, 5).unwrap(),
    );
    let missing = missing_in_sequence(&records);
    let stats = client_stats(&json, WS_V1)[0];
    let dropped =
        stats["dropped"].as_u64().unwrap() + json["live"]["handoff_dropped"].as_u64().unwrap();
    println!(
        "fast: {} loop timings of {} cycles, {missing} missing, {dropped} dropped: {}",
        records.len(),
        json["timing"]["cycles"],
        json["live"]
    );
    assert!(!records.is_empty(), "no loop timings from the fast run");
    assert!(missing <= dropped, "{missing} missing, {dropped} dropped");
    assert_eq!(
        LogReader::open(dir.path().join("fast-controller.mcap"))
            .unwrap()
            .controller_cycles()
            .unwrap()
            .len() as u64,
        json["timing"]["cycles"].as_u64().unwrap(),
        "the log is complete"
    );
}

#[test]
fn bad_live_settings_are_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    for (text, key, reason) in [
        (
            "[live]\naddress = \"localhost\"\n",
            "live.address",
            "IP address and port",
        ),
        (
            "[live]\naddress = \"0.0.0.0:8765\"\n",
            "live.address",
            "live.allow_remote = true",
        ),
        (
            "[live]\naddress = \"127.0.0.1:65535\"\n",
            "live.address",
            "port + 1",
        ),
        (
            "[live]\nplant_address = \"10.1.2.3:9\"\n",
            "live.plant_address",
            "loopback",
        ),
        ("[live]\nqueue_len = 0\n", "live.queue_len", ""),
        (
            "[live]\nplant_address = \"127.0.0.1:8765\"\n",
            "live.plant_address",
            "must differ",
        ),
        ("[live]\nqueue_len = 100000\n", "live.queue_len", "65536"),
        (
            "[live.max_rate_hz]\n\"/nope\" = 5.0\n",
            "live.max_rate_hz.\"/nope\"",
            "not a topic",
        ),
        (
            "[live.max_rate_hz]\n\"/controller/state\" = -1.0\n",
            "live.max_rate_hz.\"/controller/state\"",
            "",
        ),
        ("[live]\nenabled = \"yes\"\n", "live.enabled", ""),
        ("[live]\nport = 8765\n", "live.port", "unknown key"),
    ] {
        let path = dir.path().join("bad.toml");
        std::fs::write(&path, text).unwrap();
        let mut cmd = halc();
        cmd.args(["check-config", "--config"]).arg(&path);
        let out = output_within(cmd, Duration::from_secs(30));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{text}: {stderr}");
        assert!(stderr.contains(key), "{text}: {stderr}");
        assert!(stderr.contains(reason), "{text}: {stderr}");
    }
    // Explicitly remote is accepted.
    let path = dir.path().join("remote.toml");
    std::fs::write(
        &path,
        "[live]\naddress = \"0.0.0.0:8765\"\nallow_remote = true\n",
    )
    .unwrap();
    let mut cmd = halc();
    cmd.args(["check-config", "--config"]).arg(&path);
    assert_exit(&output_within(cmd, Duration::from_secs(30)), 0);
    // The command line's address is checked the same way, before anything starts.
    let mut cmd = halc();
    cmd.args(["run", "--live", "192.0.2.1:8765", "--duration", "1"]);
    let out = output_within(cmd, Duration::from_secs(30));
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("command line: live.address"), "{stderr}");
}

#[test]
fn a_live_port_in_use_fails_before_the_loop_starts() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port_pair();
    let _busy = TcpListener::bind(("127.0.0.1", port)).unwrap();
    let cfg = write_config(dir.path(), "cfg", &unique_robot("live-busy"), |c| {
        c.run.duration_s = 2.0;
    });
    let address = format!("127.0.0.1:{port}");
    let mut cmd = halc();
    cmd.args([
        "launch",
        "--json",
        "--log-name",
        "busy",
        "--live",
        &address,
        "--config",
    ])
    .arg(&cfg)
    .arg("--out-dir")
    .arg(dir.path());
    let out = output_within(cmd, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!("cannot serve the live view on {address}"))
            && stderr.contains("in use"),
        "{stderr}"
    );
    assert!(
        out.stdout.is_empty(),
        "no run summary: the loop never started"
    );
    assert!(
        !dir.path().join("busy-controller.mcap").exists(),
        "the controller's log is not even created"
    );
    // plant-sim alone: the same, before it serves.
    let mut cmd = Command::new(plant_sim_path());
    cmd.args(["--no-record", "--live", &address, "--config"])
        .arg(&cfg)
        .env("RUST_LOG", "warn");
    let out = output_within(cmd, Duration::from_secs(30));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("in use"), "{stderr}");
}
