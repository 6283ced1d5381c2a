//! `plot::plot_log` and `compare::compare_figure`: every figure file is written as PNG and SVG,
//! the PNG has the documented pixel size and is not blank (a real share of non-white pixels in
//! several distinct colours); and the four-controller comparison table.

use std::collections::HashSet;
use std::path::Path;

use crate::log_support::*;
use halc::config::{Config, Overrides};
use halc::control::ControllerKind;
use halc_tools::compare::{compare, compare_figure, COMPARE_FIGURE_STEM, CONTROLLERS};
use halc_tools::plot::{
    joint_figure_size, plot_log, PlotError, FIGURE_STEMS, HISTOGRAM_PX, JOINT_FIGURE_PX,
};

/// Decodes `png` and checks its size and that it is not blank.
fn assert_not_blank(png: &Path, size: (u32, u32)) {
    let img = image::open(png)
        .unwrap_or_else(|e| panic!("{}: {e}", png.display()))
        .to_rgb8();
    assert_eq!(img.dimensions(), size, "{}", png.display());
    let total = u64::from(size.0) * u64::from(size.1);
    let mut non_white = 0u64;
    let mut colours = HashSet::new();
    for p in img.pixels() {
        if p.0 != [255, 255, 255] {
            non_white += 1;
        }
        // Quantised, so antialiasing shades of one colour count once.
        colours.insert([p.0[0] / 32, p.0[1] / 32, p.0[2] / 32]);
    }
    let share = non_white as f64 / total as f64;
    assert!(
        share > 0.02 && share < 0.9,
        "{}: {:.1} % non-white",
        png.display(),
        share * 100.0
    );
    assert!(
        colours.len() >= 4,
        "{}: only {} colours",
        png.display(),
        colours.len()
    );
}

fn assert_svg(svg: &Path) {
    let text = std::fs::read_to_string(svg).unwrap();
    assert!(
        text.contains("<svg") && text.trim_end().ends_with("</svg>"),
        "{}",
        svg.display()
    );
    assert!(
        text.contains("time [s]") || text.contains("slot start [us]"),
        "{}",
        svg.display()
    );
}

#[test]
fn every_figure_is_written_as_png_and_svg_with_its_size_and_is_not_blank() {
    let dir = scratch_dir("plot_figures");
    let (log, _) = sim_log(&paper(ControllerKind::Hybrid, 8.0), &dir, "run.mcap", true);
    let out = dir.join("plots");
    let files = plot_log(&log, &out).unwrap();
    assert_eq!(files.len(), 2 * FIGURE_STEMS.len() + 1);
    assert_eq!(files.last(), Some(&out.join("foxglove-layout.json")));
    for stem in FIGURE_STEMS {
        let png = out.join(format!("{stem}.png"));
        let svg = out.join(format!("{stem}.svg"));
        assert!(files.contains(&png) && files.contains(&svg), "{stem}");
        let size = if stem == "loop_lateness_histogram" {
            HISTOGRAM_PX
        } else {
            JOINT_FIGURE_PX
        };
        assert_not_blank(&png, size);
        assert_svg(&svg);
    }
    assert_eq!(joint_figure_size(2), JOINT_FIGURE_PX);
    // The adaptive-versus-learning figure names both inputs in its legend.
    let fig4 = std::fs::read_to_string(out.join("fig4_adaptive_learning_input.svg")).unwrap();
    assert!(fig4.contains("U_a (adaptive)") && fig4.contains("U_l (learning)"));
    let (r, g, b) = halc_tools::plot::CHANGE_MARKER_RGB;
    assert!(
        !fig4.contains(&format!("#{r:02X}{g:02X}{b:02X}")),
        "a run without changes has no change line"
    );
    let hist = std::fs::read_to_string(out.join("loop_lateness_histogram.svg")).unwrap();
    assert!(hist.contains("deadline 500 us"), "the deadline is marked");
}

#[test]
fn plotting_a_plant_log_or_an_empty_file_is_refused_with_the_file_named() {
    let dir = scratch_dir("plot_refused");
    let empty = dir.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let err = plot_log(&empty, &dir.join("out")).unwrap_err();
    assert!(matches!(err, PlotError::Log(_)), "{err:?}");
    assert!(err.to_string().contains("empty.mcap"), "{err}");
    assert!(
        !dir.join("out").exists(),
        "nothing is created for a bad log"
    );
    let plant = dir.join("plant.mcap");
    plant_log(&plant, 100);
    let err = plot_log(&plant, &dir.join("out")).unwrap_err();
    assert!(matches!(err, PlotError::PlantLog { .. }), "{err:?}");
    assert!(
        err.to_string().contains("plant.mcap is a plant log"),
        "{err}"
    );
}

#[test]
fn the_comparison_has_four_controllers_and_hybrid_ends_closer_than_pd() {
    let config = Config::paper_default()
        .with_overrides(&Overrides {
            controller: None,
            duration_s: Some(24.0),
        })
        .unwrap();
    let c = compare(&config).unwrap();
    let kinds: Vec<_> = c.controllers.iter().map(|r| r.controller).collect();
    assert_eq!(kinds, CONTROLLERS);
    let row = |k: ControllerKind| c.controllers.iter().find(|r| r.controller == k).unwrap();
    let (pd, hybrid) = (row(ControllerKind::Pd), row(ControllerKind::Hybrid));
    for j in 0..2 {
        assert!(
            hybrid.joints[j].final_max_abs_error < pd.joints[j].final_max_abs_error,
            "joint {j}: hybrid {} vs pd {}",
            hybrid.joints[j].final_max_abs_error,
            pd.joints[j].final_max_abs_error
        );
        assert!(hybrid.joints[j].rms_error < pd.joints[j].rms_error);
    }
    assert!(c
        .controllers
        .iter()
        .all(|r| r.fault.is_none() && r.cycles == 24_000));
    assert_eq!(pd.joints[0].final_rms_u_adaptive, 0.0, "pd has no U_a");
    assert_eq!(pd.joints[0].final_rms_u_learning, 0.0, "pd has no U_l");
    assert_eq!(
        row(ControllerKind::Adaptive).joints[0].final_rms_u_learning,
        0.0
    );
    assert_eq!(
        row(ControllerKind::Learning).joints[0].final_rms_u_adaptive,
        0.0
    );
    assert_eq!(hybrid.joints[0].final_period_s, [20.0, 24.0]);

    let table = c.to_string();
    for kind in ["pd", "adaptive", "learning", "hybrid"] {
        assert!(
            table.lines().any(|l| l.starts_with(kind)),
            "{kind}: {table}"
        );
    }
    let json: serde_json::Value = serde_json::to_value(&c).unwrap();
    assert_eq!(json["controllers"].as_array().unwrap().len(), 4);
    assert!(
        json.get("envelopes").is_none(),
        "the figure data is not in the JSON"
    );

    let dir = scratch_dir("compare_figure");
    let files = compare_figure(&c, &dir).unwrap();
    let png = dir.join(format!("{COMPARE_FIGURE_STEM}.png"));
    assert!(files.contains(&png));
    assert_not_blank(&png, JOINT_FIGURE_PX);
    let svg = std::fs::read_to_string(dir.join(format!("{COMPARE_FIGURE_STEM}.svg"))).unwrap();
    assert!(svg.contains("hybrid") && svg.contains("adaptive"));
}
