//! The shipped Foxglove layout only plots message paths that exist in the controller log of
//! the two-link arm (topic, field and array index checked against the generated schemas).

use halc::record::{
    cycle_schema_text, Channel as _, ControllerCycleRecord, CycleRecord, LogLayout,
};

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

#[test]
fn every_foxglove_plot_path_names_a_recorded_field() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/config/foxglove-layout.json");
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let two_link = LogLayout::new(2, 5).unwrap();
    let mut checked = 0;
    for (panel, config) in layout["configById"].as_object().unwrap() {
        for p in config["paths"].as_array().unwrap() {
            let value = p["value"].as_str().unwrap();
            let (topic, field) = value.split_once('.').unwrap();
            let channel = *ControllerCycleRecord::CHANNELS
                .iter()
                .find(|c| c.spec().topic == topic)
                .unwrap_or_else(|| panic!("{panel}: unknown topic in {value}"));
            let schema = cycle_schema_text::<ControllerCycleRecord>(channel, two_link);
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
    // Tracking error (2), three torque parts per joint (6), lateness and compute time (2).
    assert_eq!(checked, 10);
    let panels = layout["layout"].to_string();
    for id in layout["configById"].as_object().unwrap().keys() {
        assert!(
            panels.contains(id.as_str()),
            "panel {id} not placed in the layout"
        );
    }
}
