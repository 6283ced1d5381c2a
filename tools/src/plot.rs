//! `halc plot`: the paper's Figures 2-5 and a loop-lateness histogram from a controller log, as
//! PNG and SVG (plotters).
//!
//! Figures (each `<name>.png` and `<name>.svg` in the output directory, one panel per joint):
//!
//! | file | content |
//! |---|---|
//! | `fig2_desired_trajectory` | desired trajectory `q_d` [rad] vs time [s] (paper Fig. 2) |
//! | `fig3_position_error` | position error `q - q_d` [rad] (paper Fig. 3) |
//! | `fig4_adaptive_learning_input` | `U_a` (solid) and `U_l` (dashed) [Nm] (paper Fig. 4) |
//! | `fig5_pd_input` | `U_pd` [Nm] (paper Fig. 5) |
//! | `loop_lateness_histogram` | wake-up lateness and publish time after the slot start [us], log counts, deadline marked |
//!
//! and `foxglove-layout.json`, the Foxglove layout for the log's joints
//! ([`crate::foxglove::foxglove_layout`]).
//!
//! Long runs are reduced to the minimum and maximum of each pixel column (in time order), so
//! peaks survive. Text is rendered with DejaVu Sans (`assets/fonts/`, licence next to it),
//! embedded in the binary and registered with plotters once.
//!
//! The same drawing code renders [`crate::compare::compare_figure`].

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use halc::change::AppliedChange;
use halc::record::{ControllerCycleRecord, LogReader};
use plotters::coord::combinators::IntoLogRange;
use plotters::coord::ranged1d::{AsRangedCoord, Ranged, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use thiserror::Error;

use crate::report::ReportError;

/// The embedded font (DejaVu Sans 2.37, Bitstream Vera + Arev licence).
static FONT_TTF: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
/// The plotters font family name the figures use.
const FONT: &str = "sans-serif";

/// Size of the per-joint figures [px] (one panel per joint, two panels per row).
pub const JOINT_FIGURE_PX: (u32, u32) = (1400, 520);
/// Size of the lateness histogram [px].
pub const HISTOGRAM_PX: (u32, u32) = (1100, 560);
/// Panel rows are this much taller per extra row [px].
const ROW_PX: u32 = 460;

/// File stems of the figures [`plot_log`] writes, in order.
pub const FIGURE_STEMS: [&str; 5] = [
    "fig2_desired_trajectory",
    "fig3_position_error",
    "fig4_adaptive_learning_input",
    "fig5_pd_input",
    "loop_lateness_histogram",
];

/// Why figures could not be made.
#[derive(Debug, Error)]
pub enum PlotError {
    /// The log could not be read or holds nothing to plot.
    #[error(transparent)]
    Log(#[from] ReportError),
    /// Plots are made from controller logs only.
    #[error("{path} is a plant log; plot a controller log")]
    PlantLog {
        /// The log.
        path: PathBuf,
    },
    /// The output directory could not be created.
    #[error("cannot create the output directory {path}: {source}")]
    OutputDir {
        /// The directory.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The embedded font was refused by the font rasteriser.
    #[error("the embedded font cannot be loaded")]
    Font,
    /// A file other than a figure could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Drawing or writing a figure failed.
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The figure file.
        path: PathBuf,
        /// What the backend reported.
        message: String,
    },
}

/// The default output directory for a log: `<dir>/<stem>-plots/` next to it.
pub fn default_out_dir(log_path: &Path) -> PathBuf {
    let stem = log_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "log".to_string());
    log_path
        .parent()
        .unwrap_or_else(|| Path::new(""))
        .join(format!("{stem}-plots"))
}

/// Reads the controller log at `path` and writes the figures (see the module docs) into
/// `out_dir` (created if needed). Returns the files written, PNG then SVG per figure, then the
/// Foxglove layout.
pub fn plot_log(path: impl AsRef<Path>, out_dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    let log = LogReader::open(path).map_err(ReportError::from)?;
    plot_reader(&log, out_dir)
}

/// The per-joint series of the figures: `q_d`, `error`, `U_a`, `U_l`, `U_pd`.
const SERIES_OF: [SeriesOf; 5] = [
    |c| &c.q_d,
    |c| &c.error,
    |c| &c.u_a,
    |c| &c.u_l,
    |c| &c.u_pd,
];
const Q_D: usize = 0;
const ERROR: usize = 1;
const U_A: usize = 2;
const U_L: usize = 3;
const U_PD: usize = 4;

/// Writes the figures of a log already read. The log is streamed twice (its cycles are never
/// all in memory): once for the time span of each series and the largest timing value, once to
/// reduce each series to its [`EnvelopeBuilder`] and count the histogram.
pub fn plot_reader(log: &LogReader, out_dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    if log.role() == halc::record::Role::Plant {
        return Err(PlotError::PlantLog {
            path: log.path().to_path_buf(),
        });
    }
    let experiment = log.experiment(None).map_err(ReportError::from)?;
    if log.cycle_count() == 0 {
        return Err(ReportError::NoCycles {
            path: log.path().to_path_buf(),
        }
        .into());
    }
    let dt_s = experiment.dt_s();
    let names = experiment.joint_names();
    let deadline_us = experiment.config.control_loop.deadline_ns() as f64 / 1e3;
    let controller = experiment.config.controller.kind;
    let dof = log.layout().dof.min(names.len());
    let bins = (JOINT_FIGURE_PX.0 / 2) as usize;

    // The control figures show the cycles that computed a command, against the control time
    // base (see `node::ControlCycle`): with a lockstep drive the count of those cycles, else the
    // loop slot. Stale cycles computed nothing (their parts read 0) and are left out.
    let lockstep = experiment.config.plant.clock == halc::config::PlantClock::Lockstep;
    let read_err = |e| PlotError::Log(ReportError::from(e));

    // First pass: per series and joint, the finite points and their first and last time; the
    // largest timing value.
    let mut spans = vec![[SeriesSpan::default(); SERIES_OF.len()]; dof];
    let mut timing_max_us = deadline_us;
    let mut i = 0u64;
    // The applied changes, marked at the time of the first cycle they applied to.
    let changes = AppliedChange::from_records(log.changes()).map_err(|e| {
        PlotError::Log(ReportError::Changes {
            path: log.path().to_path_buf(),
            message: e.to_string(),
        })
    })?;
    let mut change_cycles = changes.iter().map(|c| c.applied.cycle).peekable();
    let mut markers = Vec::new();
    for c in log.controller_cycles_iter().map_err(read_err)? {
        let c = c.map_err(read_err)?;
        let (lateness, publish) = timing_us(&c);
        timing_max_us = timing_max_us.max(lateness).max(publish);
        let t = if lockstep { i as f64 } else { c.cycle as f64 } * dt_s;
        while change_cycles.next_if(|&k| k <= c.cycle).is_some() {
            markers.push(t);
        }
        if c.flags & halc::record::cycle_flags::STALE != 0 {
            continue;
        }
        i += 1;
        for (j, spans) in spans.iter_mut().enumerate() {
            for (span, of) in spans.iter_mut().zip(SERIES_OF) {
                span.add(t, of(&c)[j]);
            }
        }
    }
    // Second pass: the envelopes and the histogram counts.
    let mut envelopes: Vec<Vec<EnvelopeBuilder>> = spans
        .iter()
        .map(|s| s.iter().map(|span| span.envelope(bins)).collect())
        .collect();
    let mut histogram = Histogram::new(timing_max_us, deadline_us);
    let mut i = 0u64;
    for c in log.controller_cycles_iter().map_err(read_err)? {
        let c = c.map_err(read_err)?;
        let (lateness, publish) = timing_us(&c);
        histogram.count(lateness, publish);
        if c.flags & halc::record::cycle_flags::STALE != 0 {
            continue;
        }
        let t = if lockstep { i as f64 } else { c.cycle as f64 } * dt_s;
        i += 1;
        for (j, envelopes) in envelopes.iter_mut().enumerate() {
            for (envelope, of) in envelopes.iter_mut().zip(SERIES_OF) {
                envelope.push(t, of(&c)[j]);
            }
        }
    }
    // Per joint, per series: the reduced points, taken once by the panel that shows them.
    let mut columns: Vec<Vec<Option<Points>>> = envelopes
        .into_iter()
        .map(|e| e.into_iter().map(|e| Some(e.finish())).collect())
        .collect();
    create_dir(out_dir)?;

    let mut joint_panels = |y_label: &str, parts: &[(&str, RGBColor, Stroke, usize)]| {
        (0..dof)
            .map(|j| Panel {
                title: names[j].clone(),
                y_label: y_label.to_string(),
                series: parts
                    .iter()
                    .map(|&(label, color, stroke, of)| Series {
                        label: label.to_string(),
                        color,
                        stroke,
                        points: columns[j][of].take().unwrap_or_default(),
                    })
                    .collect(),
            })
            .collect::<Vec<_>>()
    };
    let blue = RGBColor(31, 95, 170);
    let red = RGBColor(200, 40, 40);
    let green = RGBColor(30, 130, 60);
    let black = RGBColor(20, 20, 20);
    let figures = [
        TimeFigure {
            title: "Desired trajectories q_d(t)".to_string(),
            panels: joint_panels("q_d [rad]", &[("q_d", black, Stroke::Solid, Q_D)]),
            log_y: false,
            markers: Vec::new(),
        },
        TimeFigure {
            title: format!("Position tracking error ({controller})"),
            panels: joint_panels(
                "error q - q_d [rad]",
                &[("q - q_d", blue, Stroke::Solid, ERROR)],
            ),
            log_y: false,
            markers: Vec::new(),
        },
        TimeFigure {
            title: format!("Adaptive and learning control inputs ({controller})"),
            panels: joint_panels(
                "torque [Nm]",
                &[
                    ("U_a (adaptive)", blue, Stroke::Solid, U_A),
                    ("U_l (learning)", red, Stroke::Dashed, U_L),
                ],
            ),
            log_y: false,
            markers: Vec::new(),
        },
        TimeFigure {
            title: format!("PD control input ({controller})"),
            panels: joint_panels("U_pd [Nm]", &[("U_pd", green, Stroke::Solid, U_PD)]),
            log_y: false,
            markers: Vec::new(),
        },
    ];
    let mut figures = figures;
    for figure in &mut figures {
        figure.markers.clone_from(&markers);
    }
    let mut files = Vec::new();
    for (figure, stem) in figures.iter().zip(FIGURE_STEMS) {
        let size = joint_figure_size(figure.panels.len());
        files.extend(save(out_dir, stem, size, &|root| {
            draw_time_figure(root, figure)
        })?);
    }
    files.extend(save(out_dir, FIGURE_STEMS[4], HISTOGRAM_PX, &|root| {
        draw_histogram(root, &histogram)
    })?);
    let layout = out_dir.join(crate::foxglove::LAYOUT_FILE);
    let text = serde_json::to_string_pretty(&crate::foxglove::foxglove_layout(&names[..dof]))
        .expect("a JSON value serialises");
    std::fs::write(&layout, text + "\n").map_err(|source| PlotError::Write {
        path: layout.clone(),
        source,
    })?;
    files.push(layout);
    Ok(files)
}

/// A cycle's wake-up lateness and publish time after the slot start [us].
fn timing_us(c: &ControllerCycleRecord) -> (f64, f64) {
    (
        c.lateness_ns.max(0) as f64 / 1e3,
        c.publish_ns.saturating_sub(c.slot_start_ns) as f64 / 1e3,
    )
}

/// The finite points of a series: how many, the first and last time [s].
#[derive(Debug, Clone, Copy, Default)]
struct SeriesSpan {
    finite: usize,
    t_first: f64,
    t_last: f64,
}

impl SeriesSpan {
    fn add(&mut self, t: f64, y: f64) {
        if t.is_finite() && y.is_finite() {
            if self.finite == 0 {
                self.t_first = t;
            }
            self.t_last = t;
            self.finite += 1;
        }
    }

    fn envelope(&self, bins: usize) -> EnvelopeBuilder {
        EnvelopeBuilder::new(bins, self.finite, self.t_first, self.t_last)
    }
}

type SeriesOf = fn(&ControllerCycleRecord) -> &[f64; 8];

fn create_dir(dir: &Path) -> Result<(), PlotError> {
    std::fs::create_dir_all(dir).map_err(|source| PlotError::OutputDir {
        path: dir.to_path_buf(),
        source,
    })
}

/// The pixel size of a per-joint figure with `panels` panels (two per row).
pub fn joint_figure_size(panels: usize) -> (u32, u32) {
    let rows = panels.div_ceil(2).max(1) as u32;
    (JOINT_FIGURE_PX.0, JOINT_FIGURE_PX.1 + (rows - 1) * ROW_PX)
}

/// Reduces a time series to at most two points per bin of equal time width: the minimum and
/// the maximum of the bin, in their time order. Series of at most `2 * bins` points are
/// returned as they are. Non-finite values are dropped.
pub fn envelope(points: &[(f64, f64)], bins: usize) -> Vec<(f64, f64)> {
    let mut span = SeriesSpan::default();
    for &(t, y) in points {
        span.add(t, y);
    }
    let mut builder = span.envelope(bins);
    for &(t, y) in points {
        builder.push(t, y);
    }
    builder.finish()
}

/// Points of a series: (time [s], value).
type Points = Vec<(f64, f64)>;
/// A bin's extreme point: its position in the series and the point.
type Extreme = (u64, (f64, f64));

/// [`envelope`] one point at a time, in bounded memory (at most `2 * bins` points): it needs
/// the series' count of finite points and their first and last time up front (a first pass).
#[derive(Debug, Clone)]
pub struct EnvelopeBuilder {
    bins: usize,
    /// Every finite point is kept (there are at most `2 * bins`).
    keep_all: bool,
    t0: f64,
    span: f64,
    out: Vec<(f64, f64)>,
    /// The bin being filled: its index, and its lowest and highest point with their positions
    /// (the first of equal values).
    bin: Option<(usize, Extreme, Extreme)>,
    seen: u64,
}

impl EnvelopeBuilder {
    /// For a series of `finite` finite points from `t_first` to `t_last` [s].
    pub fn new(bins: usize, finite: usize, t_first: f64, t_last: f64) -> Self {
        let keep_all = finite <= 2 * bins.max(1);
        Self {
            bins,
            keep_all,
            t0: t_first,
            span: (t_last - t_first).max(f64::MIN_POSITIVE),
            out: Vec::with_capacity(if keep_all { finite } else { 2 * bins }),
            bin: None,
            seen: 0,
        }
    }

    /// Adds the next point (non-finite ones are dropped).
    pub fn push(&mut self, t: f64, y: f64) {
        if !(t.is_finite() && y.is_finite()) {
            return;
        }
        if self.keep_all {
            self.out.push((t, y));
            return;
        }
        let bin = (((t - self.t0) / self.span * self.bins as f64) as usize).min(self.bins - 1);
        let at = self.seen;
        self.seen += 1;
        match &mut self.bin {
            Some((b, lo, hi)) if *b == bin => {
                if y < lo.1 .1 {
                    *lo = (at, (t, y));
                }
                if y > hi.1 .1 {
                    *hi = (at, (t, y));
                }
            }
            _ => {
                self.flush();
                self.bin = Some((bin, (at, (t, y)), (at, (t, y))));
            }
        }
    }

    fn flush(&mut self) {
        if let Some((_, lo, hi)) = self.bin.take() {
            let (a, b) = if lo.0 <= hi.0 { (lo, hi) } else { (hi, lo) };
            self.out.push(a.1);
            if b.0 != a.0 {
                self.out.push(b.1);
            }
        }
    }

    /// The reduced series.
    pub fn finish(mut self) -> Vec<(f64, f64)> {
        self.flush();
        self.out
    }
}

// ----- figure descriptions -----

/// How a series is stroked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Stroke {
    Solid,
    Dashed,
}

/// Colour of the dashed vertical line at each applied parameter change.
pub const CHANGE_MARKER_RGB: (u8, u8, u8) = (150, 110, 20);

/// One line of a panel.
#[derive(Debug, Clone)]
pub(crate) struct Series {
    pub label: String,
    pub color: RGBColor,
    pub stroke: Stroke,
    pub points: Vec<(f64, f64)>,
}

/// One chart of a figure, against time [s].
#[derive(Debug, Clone)]
pub(crate) struct Panel {
    pub title: String,
    pub y_label: String,
    pub series: Vec<Series>,
}

/// A figure of panels against time, two per row.
#[derive(Debug, Clone)]
pub(crate) struct TimeFigure {
    pub title: String,
    pub panels: Vec<Panel>,
    /// Logarithmic y axis (values <= 0 are left out).
    pub log_y: bool,
    /// Times of the applied parameter changes [s], drawn as vertical lines.
    pub markers: Vec<f64>,
}

pub(crate) struct Histogram {
    bin_us: f64,
    x_max_us: f64,
    deadline_us: f64,
    /// (label, colour, counts per bin).
    series: Vec<(String, RGBColor, Vec<u64>)>,
}

impl Histogram {
    /// Empty wake-up lateness and publish-time histograms reaching past `max_us` and the
    /// deadline [us].
    fn new(max_us: f64, deadline_us: f64) -> Self {
        let x_max_us = nice_ceiling(max_us.max(deadline_us) * 1.05);
        let bins = 200;
        Histogram {
            bin_us: x_max_us / bins as f64,
            x_max_us,
            deadline_us,
            series: vec![
                (
                    "wake-up lateness".to_string(),
                    RGBColor(31, 95, 170),
                    vec![0; bins],
                ),
                (
                    "publish after slot start (lateness + compute)".to_string(),
                    RGBColor(230, 130, 20),
                    vec![0; bins],
                ),
            ],
        }
    }

    /// Counts one cycle's lateness and publish time [us].
    fn count(&mut self, lateness_us: f64, publish_us: f64) {
        for ((_, _, counts), v) in self.series.iter_mut().zip([lateness_us, publish_us]) {
            let last = counts.len() - 1;
            counts[((v / self.bin_us) as usize).min(last)] += 1;
        }
    }
}

/// The smallest round number (1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6 or 8 times a power of ten) that
/// is >= `x`.
fn nice_ceiling(x: f64) -> f64 {
    if !(x.is_finite() && x > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(x.log10().floor());
    [1.0, 1.2, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0]
        .iter()
        .map(|m| m * p)
        .find(|v| *v >= x)
        .unwrap_or(10.0 * p)
}

// ----- rendering -----

type DrawResult = Result<(), String>;

fn ensure_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| plotters::style::register_font(FONT, FontStyle::Normal, FONT_TTF).is_ok());
    if ok {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}

/// Draws a figure to `<dir>/<stem>.png` and `<dir>/<stem>.svg` (the SVG by replaying the same
/// drawing through the SVG backend).
fn save(
    dir: &Path,
    stem: &str,
    size: (u32, u32),
    render: &dyn Fn(&dyn AnyArea) -> DrawResult,
) -> Result<Vec<PathBuf>, PlotError> {
    ensure_font()?;
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    let draw_err = |path: &Path, message: String| PlotError::Draw {
        path: path.to_path_buf(),
        message,
    };
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        render(&root).map_err(|m| draw_err(&png, m))?;
        root.present().map_err(|e| draw_err(&png, e.to_string()))?;
    }
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        render(&root).map_err(|m| draw_err(&svg, m))?;
        root.present().map_err(|e| draw_err(&svg, e.to_string()))?;
    }
    Ok(vec![png, svg])
}

/// A drawing area of either backend, for the figure functions.
pub(crate) trait AnyArea {
    fn time_figure(&self, figure: &TimeFigure) -> DrawResult;
    fn histogram(&self, histogram: &Histogram) -> DrawResult;
}

impl<DB: DrawingBackend> AnyArea for DrawingArea<DB, Shift> {
    fn time_figure(&self, figure: &TimeFigure) -> DrawResult {
        time_figure_on(self, figure).map_err(|e| e.to_string())
    }
    fn histogram(&self, histogram: &Histogram) -> DrawResult {
        histogram_on(self, histogram).map_err(|e| e.to_string())
    }
}

fn draw_time_figure(root: &dyn AnyArea, figure: &TimeFigure) -> DrawResult {
    root.time_figure(figure)
}

fn draw_histogram(root: &dyn AnyArea, histogram: &Histogram) -> DrawResult {
    root.histogram(histogram)
}

/// Writes a time figure as PNG and SVG.
pub(crate) fn save_time_figure(
    dir: &Path,
    stem: &str,
    figure: &TimeFigure,
) -> Result<Vec<PathBuf>, PlotError> {
    create_dir(dir)?;
    let size = joint_figure_size(figure.panels.len());
    save(dir, stem, size, &|root: &dyn AnyArea| {
        draw_time_figure(root, figure)
    })
}

type AreaResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

fn time_figure_on<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    figure: &TimeFigure,
) -> AreaResult<DB> {
    root.fill(&WHITE)?;
    let body = root.titled(&figure.title, (FONT, 28).into_font().color(&BLACK))?;
    let cols = figure.panels.len().clamp(1, 2);
    let rows = figure.panels.len().div_ceil(2).max(1);
    let areas = body.split_evenly((rows, cols));
    let (t0, t1) = figure
        .panels
        .iter()
        .flat_map(|p| &p.series)
        .flat_map(|s| &s.points)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(t, _)| {
            (lo.min(t), hi.max(t))
        });
    let x = if t0 < t1 { t0..t1 } else { 0.0..1.0 };
    for (panel, area) in figure.panels.iter().zip(&areas) {
        if figure.log_y {
            let y = log_range(panel);
            panel_on(
                area,
                panel,
                x.clone(),
                y.log_scale(),
                true,
                &figure.markers,
                &|v: &f64| format!("{v:.0e}"),
            )?;
        } else {
            let y = linear_range(panel);
            let span = y.end - y.start;
            panel_on(
                area,
                panel,
                x.clone(),
                y,
                false,
                &figure.markers,
                &move |v: &f64| tick_label(*v, span),
            )?;
        }
    }
    Ok(())
}

fn tick_label(v: f64, span: f64) -> String {
    // Ticks at (or rounding to) zero print as 0, not -0.
    let v = if v.abs() < span * 1e-6 { 0.0 } else { v };
    let text = tick_text(v, span);
    match text.strip_prefix('-') {
        Some(rest) if rest.bytes().all(|b| b == b'0' || b == b'.') => rest.to_string(),
        _ => text,
    }
}

fn tick_text(v: f64, span: f64) -> String {
    if span >= 10.0 {
        format!("{v:.0}")
    } else if span >= 1.0 {
        format!("{v:.1}")
    } else if span >= 0.1 {
        format!("{v:.2}")
    } else if span >= 0.01 {
        format!("{v:.3}")
    } else {
        format!("{v:.1e}")
    }
}

fn linear_range(panel: &Panel) -> Range<f64> {
    let (lo, hi) = panel
        .series
        .iter()
        .flat_map(|s| &s.points)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, y)| {
            (lo.min(y), hi.max(y))
        });
    if !(lo.is_finite() && hi.is_finite()) {
        return -1.0..1.0;
    }
    let pad = ((hi - lo) * 0.06)
        .max(hi.abs().max(lo.abs()) * 1e-3)
        .max(1e-9);
    (lo - pad)..(hi + pad)
}

fn log_range(panel: &Panel) -> Range<f64> {
    let (lo, hi) = panel
        .series
        .iter()
        .flat_map(|s| &s.points)
        .filter(|(_, y)| *y > 0.0)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, y)| {
            (lo.min(y), hi.max(y))
        });
    if !(lo.is_finite() && hi.is_finite()) {
        return 1e-6..1.0;
    }
    let lo = 10f64.powf(lo.log10().floor());
    let hi = 10f64.powf(hi.log10().ceil()).max(lo * 10.0);
    lo..hi
}

fn panel_on<DB, Y>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    x: Range<f64>,
    y: Y,
    positive_only: bool,
    markers: &[f64],
    y_format: &dyn Fn(&f64) -> String,
) -> AreaResult<DB>
where
    DB: DrawingBackend,
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    // Whole seconds for the paper's 120 s, tenths for a run of a few seconds.
    let x_span = x.end - x.start;
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, (FONT, 22).into_font().color(&BLACK))
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(80)
        .build_cartesian_2d(x, y)?;
    chart
        .configure_mesh()
        .x_desc("time [s]")
        .y_desc(panel.y_label.as_str())
        .label_style((FONT, 16).into_font().color(&BLACK))
        .axis_desc_style((FONT, 18).into_font().color(&BLACK))
        .x_label_formatter(&|v| tick_label(*v, x_span))
        .y_label_formatter(y_format)
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(205, 205, 205))
        .draw()?;
    let y_range = chart.y_range();
    let (r, g, b) = CHANGE_MARKER_RGB;
    for &t in markers {
        chart.draw_series(DashedLineSeries::new(
            [(t, y_range.start), (t, y_range.end)],
            4,
            4,
            ShapeStyle::from(&RGBColor(r, g, b)).stroke_width(2),
        ))?;
    }
    for s in &panel.series {
        let style = ShapeStyle::from(&s.color).stroke_width(2);
        let points = s
            .points
            .iter()
            .copied()
            .filter(move |&(_, v)| !positive_only || v > 0.0);
        let color = s.color;
        let anno = match s.stroke {
            Stroke::Solid => chart.draw_series(LineSeries::new(points, style))?,
            Stroke::Dashed => chart.draw_series(DashedLineSeries::new(points, 7, 5, style))?,
        };
        anno.label(s.label.as_str()).legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
        });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, 16).into_font().color(&BLACK))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(120, 120, 120))
        .draw()?;
    Ok(())
}

fn histogram_on<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    h: &Histogram,
) -> AreaResult<DB> {
    root.fill(&WHITE)?;
    let max_count = h
        .series
        .iter()
        .flat_map(|(_, _, c)| c)
        .copied()
        .max()
        .unwrap_or(1)
        .max(1);
    let floor = 0.5;
    let y_top = 10f64.powf((max_count as f64 * 2.0).log10().ceil());
    let mut chart = ChartBuilder::on(root)
        .caption(
            "Control loop timing: lateness after the slot start",
            (FONT, 26).into_font().color(&BLACK),
        )
        .margin(16)
        .x_label_area_size(52)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..h.x_max_us, (floor..y_top).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("time after the slot start [us]")
        .y_desc("cycles per bin")
        .label_style((FONT, 16).into_font().color(&BLACK))
        .axis_desc_style((FONT, 18).into_font().color(&BLACK))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(205, 205, 205))
        .draw()?;
    for (label, color, counts) in &h.series {
        let color = *color;
        let bars = counts
            .iter()
            .enumerate()
            .filter(|(_, &n)| n > 0)
            .map(|(i, &n)| {
                let x0 = i as f64 * h.bin_us;
                Rectangle::new(
                    [(x0, floor), (x0 + h.bin_us, n as f64)],
                    color.mix(0.55).filled(),
                )
            });
        chart
            .draw_series(bars)?
            .label(label.as_str())
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], color.filled()));
    }
    let red = RGBColor(200, 30, 30);
    chart
        .draw_series(DashedLineSeries::new(
            [(h.deadline_us, floor), (h.deadline_us, y_top)],
            10,
            6,
            red.stroke_width(3),
        ))?
        .label(format!("deadline {:.0} us", h.deadline_us))
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], red.stroke_width(3)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, 16).into_font().color(&BLACK))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(120, 120, 120))
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_envelope_keeps_each_bins_extremes_in_time_order() {
        let pts: Vec<(f64, f64)> = (0..10_000)
            .map(|i| {
                let t = i as f64 * 1e-3;
                let spike = if i == 4321 { 50.0 } else { 0.0 };
                (t, (t * 7.0).sin() + spike)
            })
            .collect();
        let env = envelope(&pts, 100);
        assert!(env.len() <= 200 && env.len() >= 100, "{}", env.len());
        assert!(env.windows(2).all(|w| w[0].0 < w[1].0), "time order");
        assert!(env.iter().any(|&(_, y)| y > 49.0), "the spike survives");
        let min = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        assert!(env.iter().any(|&(_, y)| y == min), "the minimum survives");
        assert_eq!(envelope(&pts[..150], 100).len(), 150, "short series pass");
    }

    #[test]
    fn non_finite_points_are_dropped_from_the_envelope() {
        let pts = [
            (0.0, 1.0),
            (1.0, f64::NAN),
            (2.0, f64::INFINITY),
            (3.0, 2.0),
        ];
        assert_eq!(envelope(&pts, 10), vec![(0.0, 1.0), (3.0, 2.0)]);
    }

    #[test]
    fn nice_ceilings_are_one_two_or_five_times_a_power_of_ten() {
        assert_eq!(nice_ceiling(525.0), 600.0);
        assert_eq!(nice_ceiling(180.0), 200.0);
        assert_eq!(nice_ceiling(3.2), 4.0);
        assert_eq!(nice_ceiling(f64::NAN), 1.0);
    }

    #[test]
    fn tick_labels_never_read_minus_zero() {
        assert_eq!(tick_label(-1e-17, 2.0), "0.0");
        assert_eq!(tick_label(-0.04, 2.0), "0.0");
        assert_eq!(tick_label(-0.4, 2.0), "-0.4");
        assert_eq!(tick_label(0.02, 0.05), "0.020");
        assert_eq!(tick_label(0.002, 0.005), "2.0e-3");
    }

    #[test]
    fn the_default_output_directory_is_next_to_the_log() {
        assert_eq!(
            default_out_dir(Path::new("runs/2024-run.mcap")),
            PathBuf::from("runs/2024-run-plots")
        );
    }
}
