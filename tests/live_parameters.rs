//! Foxglove's parameter panel against a real `halc launch --live` (lockstep plant-sim, the
//! controller in real time at 1 kHz), with the protocol client of `live_view.rs` (tungstenite,
//! none of halc's server code): `getParameters` lists the keys that change at run time with
//! the config's values (arrays as `float64_array`); a valid `setParameters` is applied (the
//! reply has the new value, the log a `/controller/changes` record with source `foxglove`, the
//! client receives that record live, a subscribed client gets the update); invalid ones
//! (condition (26), a wrong type) are refused whole with a status naming the key and leave no
//! record; a `halc ctl set` change is pushed to the subscribed client; the log replays bit for
//! bit.

use std::time::Duration;

use halc::change::{AppliedChange, ChangeSource};
use halc::config::Config;
use halc::record::{decode_change, LogReader};
use serde_json::{json, Value};

use crate::live_view::{
    assert_same_bytes_as_the_log, free_port_pair, live_config, spawn_halc, Client, Data, WS_V1,
};
use crate::support::*;

const SDK_V1: &str = "foxglove.sdk.v1";
const WAIT: Duration = Duration::from_secs(10);

/// The parameter named `name` in a `parameterValues` message.
fn param<'a>(msg: &'a Value, name: &str) -> Option<&'a Value> {
    msg["parameters"]
        .as_array()?
        .iter()
        .find(|p| p["name"] == name)
}

/// Reads until the `parameterValues` answering `id` arrived; returns it.
fn answer(client: &mut Client, data: &mut Vec<Data>, id: &str) -> Value {
    let got = client.read_until(WAIT, data, |c| {
        c.parameter_values.iter().any(|v| v["id"] == id)
    });
    assert!(got, "no parameterValues answering {id}");
    client
        .parameter_values
        .iter()
        .find(|v| v["id"] == id)
        .unwrap()
        .clone()
}

/// Reads until an update (a `parameterValues` without id) gives `name` the value `value`.
fn wait_update(client: &mut Client, name: &str, value: &Value) {
    let got = client.read_until(WAIT, &mut Vec::new(), |c| {
        c.parameter_values
            .iter()
            .any(|v| v.get("id").is_none() && param(v, name).is_some_and(|p| &p["value"] == value))
    });
    assert!(
        got,
        "no update of {name} to {value}: {:?}",
        client.parameter_values
    );
}

/// The status refusing a `setParameters`, after `before` statuses.
fn refusal(client: &mut Client, data: &mut Vec<Data>, before: usize) -> String {
    let is_refusal = |s: &Value| {
        s["level"] == 2
            && s["message"]
                .as_str()
                .is_some_and(|m| m.starts_with("setParameters refused: "))
    };
    let got = client.read_until(WAIT, data, |c| c.statuses[before..].iter().any(is_refusal));
    assert!(got, "no refusal status: {:?}", &client.statuses[before..]);
    let s = client.statuses[before..]
        .iter()
        .find(|s| is_refusal(s))
        .unwrap();
    s["message"].as_str().unwrap().to_owned()
}

fn set(client: &mut Client, id: &str, name: &str, value: Value, type_hint: Option<&str>) {
    let mut p = json!({ "name": name, "value": value });
    if let Some(t) = type_hint {
        p["type"] = Value::from(t);
    }
    client.send(json!({ "op": "setParameters", "parameters": [p], "id": id }));
}

#[test]
fn foxglove_parameter_changes_are_applied_recorded_pushed_refused_whole_and_replayed() {
    let _timing = timing_lock();
    let dir = tempfile::tempdir().unwrap();
    let port = free_port_pair();
    let robot = unique_robot("live-params");
    let cfg = live_config(dir.path(), &robot, port, 8.0);
    let config = Config::load(&cfg).unwrap();
    let launch = spawn_halc(
        &["launch", "--json", "--log-name", "params"],
        &cfg,
        dir.path(),
    );

    let mut panel = Client::connect(port, WS_V1, Duration::from_secs(30));
    let mut watcher = Client::connect(port, SDK_V1, Duration::from_secs(5));
    assert_eq!(
        panel.server_info["capabilities"],
        json!(["parameters", "parametersSubscribe"])
    );
    watcher.send(json!({ "op": "subscribeParameterUpdates", "parameterNames": [] }));
    // A round trip: the subscription is in place before any change.
    watcher.send(json!({ "op": "getParameters", "parameterNames": [], "id": "w" }));
    answer(&mut watcher, &mut Vec::new(), "w");
    let changes_channel = panel.channel("/controller/changes").id;
    panel.send(json!({
        "op": "subscribe",
        // `Client::of` finds a channel's messages by subscription id = channel id + 100.
        "subscriptions": [{ "id": changes_channel + 100, "channelId": changes_channel }],
    }));
    let mut data = Vec::new();

    // Every key that changes at run time, with the config's values.
    panel.send(json!({ "op": "getParameters", "parameterNames": [], "id": "all" }));
    let all = answer(&mut panel, &mut data, "all");
    let names: Vec<&str> = all["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    for key in [
        "controller.alpha",
        "controller.k",
        "controller.k_l",
        "controller.k_a",
        "controller.beta",
        "controller.torque_limit_nm",
        "controller.error_limit_rad",
        "safety.qd_limit_rad_s",
        "safety.torque_rate_limit_nm_s",
        "safety.q_limit_rad",
        "safety.saturation_limit_s",
        "trajectory.joint[0].segment",
        "trajectory.joint[1].segment",
    ] {
        assert!(names.contains(&key), "{key} not among {names:?}");
    }
    assert!(
        names
            .iter()
            .all(|n| ["controller.", "safety.", "trajectory.joint["]
                .iter()
                .any(|p| n.starts_with(p))
                && !n.starts_with("controller.kind")
                && !n.starts_with("safety.startup")),
        "only keys that change at run time: {names:?}"
    );
    let c = &config.controller;
    for (key, value) in [
        ("controller.k", json!(c.k)),
        ("controller.k_l", json!(c.k_l)),
        ("controller.alpha", json!(c.alpha)),
        ("controller.torque_limit_nm", json!(c.torque_limit_nm)),
        ("controller.error_limit_rad", json!(c.error_limit_rad)),
    ] {
        let p = param(&all, key).unwrap();
        assert_eq!(
            (&p["value"], &p["type"]),
            (&value, &json!("float64_array")),
            "{key}"
        );
    }
    let beta = param(&all, "controller.beta").unwrap();
    assert_eq!(
        (&beta["value"], &beta["type"]),
        (&json!(c.beta), &json!("float64"))
    );

    // A valid change: applied, answered with the new value, pushed to the subscriber.
    set(
        &mut panel,
        "k",
        "controller.k",
        json!([3.5, 3.5]),
        Some("float64_array"),
    );
    let before = panel.statuses.len();
    let reply = answer(&mut panel, &mut data, "k");
    assert_eq!(
        param(&reply, "controller.k").unwrap()["value"],
        json!([3.5, 3.5])
    );
    wait_update(&mut watcher, "controller.k", &json!([3.5, 3.5]));
    assert!(
        !panel.statuses[before..].iter().any(|s| s["level"] == 2),
        "{:?}",
        &panel.statuses[before..]
    );

    // Refused whole, values unchanged, the key named: condition (26), then a wrong type.
    let before = panel.statuses.len();
    set(
        &mut panel,
        "k_l",
        "controller.k_l",
        json!([3.5, 3.5]),
        Some("float64_array"),
    );
    let reply = answer(&mut panel, &mut data, "k_l");
    assert_eq!(
        param(&reply, "controller.k_l").unwrap()["value"],
        json!(c.k_l)
    );
    let why = refusal(&mut panel, &mut data, before);
    println!("refused: {why}");
    assert!(
        why.contains("controller.k_l") && why.contains("(26)"),
        "{why}"
    );
    let before = panel.statuses.len();
    set(&mut panel, "fast", "controller.k", json!("fast"), None);
    let reply = answer(&mut panel, &mut data, "fast");
    assert_eq!(
        param(&reply, "controller.k").unwrap()["value"],
        json!([3.5, 3.5])
    );
    let why = refusal(&mut panel, &mut data, before);
    println!("refused: {why}");
    assert!(why.contains("controller.k: wrong type"), "{why}");

    // A change through `halc ctl` reaches the subscriber too.
    let mut cmd = halc();
    cmd.args(["ctl", "--robot", &robot, "set", "controller.beta=0.55"]);
    assert_exit(&output_within(cmd, Duration::from_secs(30)), 0);
    wait_update(&mut watcher, "controller.beta", &json!(0.55));

    // The panel reads until the run ends and closes the connection.
    panel.read_until(Duration::from_secs(60), &mut data, |_| false);
    let out = wait_output(launch, Duration::from_secs(90));
    assert_exit(&out, 0);
    let log_path = dir.path().join("params-controller.mcap");
    let live_changes: Vec<Data> = panel.of(&data, "/controller/changes");
    let live_records: Vec<_> = live_changes
        .iter()
        .map(|d| decode_change(&d.payload).unwrap())
        .collect();
    let keyed: Vec<(&str, &str, &str)> = live_records
        .iter()
        .map(|r| (r.source.as_str(), r.key.as_str(), r.new_value.as_str()))
        .collect();
    assert_eq!(
        keyed,
        [
            ("foxglove", "controller.k", "[3.5, 3.5]"),
            ("ctl", "controller.beta", "0.55")
        ]
    );
    assert_same_bytes_as_the_log(
        &log_path,
        panel.channel("/controller/changes"),
        &live_changes,
    );

    // The log: the two applied changes, none of the refused ones.
    let log = LogReader::open(&log_path).unwrap();
    let changes = AppliedChange::from_records(log.changes()).unwrap();
    let logged: Vec<(ChangeSource, &str)> = changes
        .iter()
        .flat_map(|c| c.entries.iter().map(move |e| (c.source, e.key.as_str())))
        .collect();
    assert_eq!(
        logged,
        [
            (ChangeSource::Foxglove, "controller.k"),
            (ChangeSource::Ctl, "controller.beta")
        ]
    );

    // Replay: bit for bit.
    let mut cmd = halc();
    cmd.args(["replay", "--json"]).arg(&log_path);
    let out = output_within(cmd, Duration::from_secs(120));
    assert_exit(&out, 0);
    let replay = json_stdout(&out);
    assert_eq!(replay["changes"], 2, "{replay}");
    assert_eq!(replay["cycles"], replay["identical"], "{replay}");
}
