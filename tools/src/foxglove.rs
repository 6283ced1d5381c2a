//! The Foxglove layout for an arm's controller log: the tracking error of every joint and the
//! loop timing in the top row, one panel per joint with its three torque parts below (two per
//! row). `halc plot` writes it next to the figures (`foxglove-layout.json`, for the log's own
//! joints); `config/foxglove-layout.json` is the layout of the paper's two-link arm
//! (`tests/record_layout.rs` checks both against the generated schemas).

use serde_json::{json, Value};

/// File name of the layout in `halc plot`'s output directory.
pub const LAYOUT_FILE: &str = "foxglove-layout.json";

/// One plotted message path.
fn path(value: String, label: String) -> Value {
    json!({
        "value": value,
        "enabled": true,
        "timestampMethod": "receiveTime",
        "label": label,
    })
}

/// A Plot panel's config.
fn plot(title: String, paths: Vec<Value>) -> Value {
    json!({
        "title": title,
        "paths": paths,
        "showXAxisLabels": true,
        "showYAxisLabels": true,
        "showLegend": true,
        "legendDisplay": "floating",
        "showPlotValuesInLegend": false,
        "isSynced": true,
        "xAxisVal": "timestamp",
        "sidebarDimension": 240,
    })
}

/// A mosaic split of `first` and `second`, `first` taking `percent` of the space.
fn split(direction: &str, first: Value, second: Value, percent: f64) -> Value {
    json!({
        "direction": direction,
        "first": first,
        "second": second,
        "splitPercentage": percent,
    })
}

/// `ids` in rows of two, top to bottom, every row the same height.
fn rows_of_two(ids: &[String]) -> Value {
    let rows: Vec<Value> = ids
        .chunks(2)
        .map(|pair| match pair {
            [a, b] => split("row", json!(a), json!(b), 50.0),
            [a] => json!(a),
            _ => unreachable!("chunks(2) of a non-empty slice"),
        })
        .collect();
    stack(&rows)
}

/// `items` stacked in a column, each the same height.
fn stack(items: &[Value]) -> Value {
    match items {
        [only] => only.clone(),
        [first, rest @ ..] => split(
            "column",
            first.clone(),
            stack(rest),
            100.0 / items.len() as f64,
        ),
        [] => Value::Null,
    }
}

/// The layout for an arm whose joints are `joint_names` (in the log's order; at least one).
pub fn foxglove_layout(joint_names: &[String]) -> Value {
    let mut panels = serde_json::Map::new();
    let error = joint_names
        .iter()
        .enumerate()
        .map(|(j, name)| {
            path(
                format!("/controller/state.error[{j}]"),
                format!("e {name} [rad]"),
            )
        })
        .collect();
    panels.insert(
        "Plot!trackingerror".into(),
        plot("Tracking error e = q_d - q [rad]".into(), error),
    );
    panels.insert(
        "Plot!looplateness".into(),
        plot(
            "Loop lateness and compute time [us]".into(),
            vec![
                path(
                    "/controller/loop_timing.lateness_us".into(),
                    "lateness [us]".into(),
                ),
                path(
                    "/controller/loop_timing.compute_us".into(),
                    "compute [us]".into(),
                ),
            ],
        ),
    );
    let mut torque_ids = Vec::new();
    for (j, name) in joint_names.iter().enumerate() {
        let id = format!("Plot!torquejoint{}", j + 1);
        let parts = [("u_a", "U_a"), ("u_l", "U_l"), ("u_pd", "U_pd")]
            .into_iter()
            .map(|(field, label)| {
                path(
                    format!("/controller/torque_command.{field}[{j}]"),
                    format!("{label} {name} [Nm]"),
                )
            })
            .collect();
        panels.insert(id.clone(), plot(format!("{name} torque parts [Nm]"), parts));
        torque_ids.push(id);
    }
    let top = split(
        "row",
        json!("Plot!trackingerror"),
        json!("Plot!looplateness"),
        50.0,
    );
    let torque_rows = torque_ids.len().div_ceil(2).max(1);
    json!({
        "configById": panels,
        "globalVariables": {},
        "userNodes": {},
        "linkedGlobalVariables": [],
        "playbackConfig": {"speed": 1, "messageOrder": "receiveTime"},
        "layout": split(
            "column",
            top,
            rows_of_two(&torque_ids),
            100.0 / (torque_rows + 1) as f64,
        ),
    })
}
