//! The Foxglove layouts only plot message paths that exist in the controller log they are for
//! (topic, field and array index checked against the generated schemas): the shipped one of the
//! two-link arm, and the one `halc plot` writes for any arm of 1 to 8 joints.

use halc::record::{
    cycle_schema_text, Channel as _, ControllerCycleRecord, CycleRecord, LogLayout, MAX_DOF,
};
use halc_tools::foxglove::foxglove_layout;

/// `(type, name)` of the fields of a schema text (main message only).
fn fields(schema: &str) -> Vec<(String, String)> {
    schema
        .lines()
        .take_while(|l| !l.starts_with("===="))
        .filter_map(|l| {
            let (ty, name) = l.split_once(' ')?;
            Some((ty.to_string(), name.to_string()))
        })
        .collect()
}

/// Checks every plot path of a Foxglove layout against the controller schemas of a log with
/// `log_layout` (topic, field, array index) and that every panel is placed; returns the paths.
fn check_foxglove_layout(layout: &serde_json::Value, log_layout: LogLayout) -> usize {
    let mut checked = 0;
    for (panel, config) in layout["configById"].as_object().unwrap() {
        for p in config["paths"].as_array().unwrap() {
            let value = p["value"].as_str().unwrap();
            let (topic, field) = value.split_once('.').unwrap();
            let channel = *ControllerCycleRecord::CHANNELS
                .iter()
                .find(|c| c.spec().topic == topic)
                .unwrap_or_else(|| panic!("{panel}: unknown topic in {value}"));
            let schema = cycle_schema_text::<ControllerCycleRecord>(channel, log_layout);
            let (name, index) = match field.split_once('[') {
                Some((n, i)) => (n, Some(i.trim_end_matches(']').parse::<usize>().unwrap())),
                None => (field, None),
            };
            let (ty, _) = fields(&schema)
                .into_iter()
                .find(|(_, n)| n == name)
                .unwrap_or_else(|| panic!("{panel}: no field `{name}` in {topic}"));
            match index {
                Some(i) => {
                    let len: usize = ty
                        .strip_prefix("float64[")
                        .and_then(|t| t.strip_suffix(']'))
                        .unwrap_or_else(|| panic!("{value}: `{name}` is not an array"))
                        .parse()
                        .unwrap();
                    assert!(i < len, "{value}: index beyond float64[{len}]");
                }
                None => assert!(
                    ["float64", "int64", "uint64", "uint32"].contains(&ty.as_str()),
                    "{value}: `{ty}` is not plottable"
                ),
            }
            checked += 1;
        }
    }
    let panels = layout["layout"].to_string();
    for id in layout["configById"].as_object().unwrap().keys() {
        assert!(
            panels.contains(&format!("\"{id}\"")),
            "panel {id} not placed in the layout"
        );
    }
    checked
}

fn names(dof: usize) -> Vec<String> {
    (1..=dof).map(|j| format!("joint{j}")).collect()
}

#[test]
fn every_foxglove_plot_path_names_a_recorded_field() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/config/foxglove-layout.json");
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    // Tracking error (2), three torque parts per joint (6), lateness and compute time (2).
    assert_eq!(
        check_foxglove_layout(&layout, LogLayout::new(2, 5).unwrap()),
        10
    );
    assert_eq!(
        layout,
        foxglove_layout(&names(2)),
        "config/foxglove-layout.json is the generated layout of the paper's arm (`halc plot` \
         of a paper log writes it)"
    );
}

#[test]
fn the_foxglove_layout_of_one_to_eight_joints_plots_every_joint_from_the_schema() {
    for dof in 1..=MAX_DOF {
        let layout = foxglove_layout(&names(dof));
        let log_layout = LogLayout::new(dof, 3 + 7 * (dof - 1)).unwrap();
        // The error of each joint, its three torque parts, lateness and compute time.
        assert_eq!(
            check_foxglove_layout(&layout, log_layout),
            4 * dof + 2,
            "{dof}"
        );
        let panels = layout["configById"].as_object().unwrap();
        assert_eq!(panels.len(), dof + 2, "{dof}");
        assert_eq!(
            panels["Plot!torquejoint1"]["title"], "joint1 torque parts [Nm]",
            "{dof}"
        );
    }
}
