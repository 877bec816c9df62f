//! Pictures (PNG, plotters with an embedded DejaVu Sans, so no system fonts are
//! needed): floor heat maps with the building drawn in, time series, bar charts.
//! Every picture has a title, labelled axes with units, and a colour bar or legend.

use std::path::Path;

use crate::error::{Error, Result};

/// What plotters' drawing calls fail with, turned into [`Error::Picture`] at the edge.
type DrawResult = std::result::Result<(), Box<dyn std::error::Error>>;

fn picture_error(path: &Path) -> impl FnOnce(Box<dyn std::error::Error>) -> Error + '_ {
    move |e| Error::Picture {
        path: path.into(),
        message: e.to_string(),
    }
}
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;

const FONT: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The embedded font is valid TrueType; a failure here is a build defect.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Distinct line colours (Okabe–Ito), for series and trajectories.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 158, 115),
    RGBColor(0, 114, 178),
    RGBColor(230, 159, 0),
    RGBColor(213, 94, 0),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(240, 228, 66),
    RGBColor(0, 0, 0),
];

/// A floor rectangle to outline (racks, pillars, conveyors), m.
#[derive(Clone, Copy)]
pub struct Outline {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

/// The building's obstacles as outlines (walls left out).
pub fn outlines(world: &sim::world::World) -> Vec<Outline> {
    world
        .obstacles()
        .iter()
        .filter(|o| o.kind != sim::world::ObstacleKind::Wall)
        .map(|o| Outline {
            min: [
                o.center_m[0] - o.half_extents_m[0],
                o.center_m[1] - o.half_extents_m[1],
            ],
            max: [
                o.center_m[0] + o.half_extents_m[0],
                o.center_m[1] + o.half_extents_m[1],
            ],
        })
        .collect()
}

/// A scalar field on a regular floor grid (row-major, x fastest; NaN = no value).
pub struct Grid<'a> {
    pub origin: [f64; 2],
    pub step: f64,
    pub nx: usize,
    pub ny: usize,
    pub values: &'a [f64],
}

/// A polyline drawn over a heat map.
pub struct Track<'a> {
    pub label: &'a str,
    pub colour: RGBColor,
    pub points: &'a [(f64, f64)],
}

/// Colour scale of a heat map.
#[derive(Clone, Copy)]
pub enum Scale {
    Linear { min: f64, max: f64 },
    Log10 { min: f64, max: f64 },
}

impl Scale {
    fn unit(&self, v: f64) -> f64 {
        match *self {
            Scale::Linear { min, max } => (v - min) / (max - min),
            Scale::Log10 { min, max } => {
                (v.max(min * 1e-3).log10() - min.log10()) / (max.log10() - min.log10())
            }
        }
        .clamp(0.0, 1.0)
    }

    fn value(&self, u: f64) -> f64 {
        match *self {
            Scale::Linear { min, max } => min + u * (max - min),
            Scale::Log10 { min, max } => 10f64.powf(min.log10() + u * (max.log10() - min.log10())),
        }
    }
}

fn colour(u: f64) -> RGBColor {
    ViridisRGB::get_color_normalized(u as f32, 0.0, 1.0)
}

/// A floor heat map with obstacle outlines, tracks, and a colour bar.
fn draw_heat_map(
    path: &Path,
    title: &str,
    grid: &Grid,
    scale: Scale,
    bar_label: &str,
    obstacles: &[Outline],
    tracks: &[Track],
) -> DrawResult {
    register_font();
    let [x0, y0] = grid.origin;
    let (x1, y1) = (
        x0 + grid.step * grid.nx as f64,
        y0 + grid.step * grid.ny as f64,
    );
    let plot_w = 900u32;
    let plot_h = ((plot_w as f64) * (y1 - y0) / (x1 - x0))
        .round()
        .clamp(250.0, 1000.0) as u32;
    let root = BitMapBackend::new(path, (plot_w + 260, plot_h + 140)).into_drawing_area();
    root.fill(&WHITE)?;
    let (main, bar) = root.split_horizontally(plot_w + 110);
    let mut chart = ChartBuilder::on(&main)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .draw()?;
    chart.draw_series((0..grid.nx * grid.ny).filter_map(|k| {
        let v = grid.values[k];
        if !v.is_finite() {
            return None;
        }
        let (ix, iy) = (k % grid.nx, k / grid.nx);
        let (cx, cy) = (x0 + ix as f64 * grid.step, y0 + iy as f64 * grid.step);
        Some(Rectangle::new(
            [(cx, cy), (cx + grid.step, cy + grid.step)],
            colour(scale.unit(v)).filled(),
        ))
    }))?;
    chart.draw_series(obstacles.iter().map(|o| {
        Rectangle::new(
            [(o.min[0], o.min[1]), (o.max[0], o.max[1])],
            RGBColor(255, 255, 255).stroke_width(2),
        )
    }))?;
    for (k, t) in tracks.iter().enumerate() {
        let c = t.colour;
        // The first track (the reference) wider, so the others drawn over it show
        // where they leave it.
        let width = if k == 0 && tracks.len() > 1 { 5 } else { 2 };
        chart
            .draw_series(LineSeries::new(
                t.points.iter().copied(),
                c.stroke_width(width),
            ))?
            .label(t.label)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(3)));
    }
    if !tracks.is_empty() {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
    }
    colour_bar(&bar, scale, bar_label)?;
    root.present()
        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    Ok(())
}

pub fn heat_map(
    path: &Path,
    title: &str,
    grid: &Grid,
    scale: Scale,
    bar_label: &str,
    obstacles: &[Outline],
    tracks: &[Track],
) -> Result<()> {
    draw_heat_map(path, title, grid, scale, bar_label, obstacles, tracks)
        .map_err(picture_error(path))
}

fn colour_bar(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    scale: Scale,
    label: &str,
) -> DrawResult {
    macro_rules! bar {
        ($range:expr) => {{
            let mut chart = ChartBuilder::on(area)
                .margin_top(50)
                .margin_bottom(57)
                .margin_right(10)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..1.0, $range)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .disable_x_axis()
                .y_desc(label)
                .label_style(("sans-serif", 14))
                .axis_desc_style(("sans-serif", 16))
                .draw()?;
            chart.draw_series((0..200).map(|k| {
                let (u0, u1) = (k as f64 / 200.0, (k + 1) as f64 / 200.0);
                Rectangle::new(
                    [(0.0, scale.value(u0)), (1.0, scale.value(u1))],
                    colour((u0 + u1) / 2.0).filled(),
                )
            }))?;
        }};
    }
    match scale {
        Scale::Linear { min, max } => bar!(min..max),
        Scale::Log10 { min, max } => bar!((min..max).log_scale()),
    }
    Ok(())
}

/// One line of a time-series chart.
pub struct Series<'a> {
    pub label: String,
    pub colour: RGBColor,
    pub points: &'a [(f64, f64)],
}

/// Lines over a shared x axis; `log_y` for a logarithmic y axis; `hlines` are
/// labelled dashed reference levels; `shade` are x intervals shaded grey.
#[allow(clippy::too_many_arguments)]
fn draw_lines(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    log_y: bool,
    hlines: &[(f64, &str)],
    shade: &[(f64, f64)],
) -> DrawResult {
    register_font();
    let root = BitMapBackend::new(path, (1100, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let all = series.iter().flat_map(|s| s.points.iter());
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in all {
        if !(x.is_finite() && y.is_finite()) || (log_y && y <= 0.0) {
            continue;
        }
        xmin = xmin.min(x);
        xmax = xmax.max(x);
        ymin = ymin.min(y);
        ymax = ymax.max(y);
    }
    for &(y, _) in hlines {
        ymin = ymin.min(y);
        ymax = ymax.max(y);
    }
    if xmin >= xmax {
        return Err(format!("nothing to plot for {}", path.display()).into());
    }
    if ymin >= ymax {
        ymax = ymin + 1.0;
    }
    macro_rules! body {
        ($chart:expr, $y0:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(y_label)
                .label_style(("sans-serif", 15))
                .axis_desc_style(("sans-serif", 17))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()?;
            for &(a, b) in shade {
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(a, $y0), (b, ymax * if log_y { 2.0 } else { 1.05 })],
                    RGBColor(220, 220, 220).mix(0.6).filled(),
                )))?;
            }
            for (k, &(y, label)) in hlines.iter().enumerate() {
                let c = [RGBColor(70, 70, 70), RGBColor(150, 150, 150)][k % 2];
                chart
                    .draw_series(DashedLineSeries::new(
                        [(xmin, y), (xmax, y)],
                        8,
                        5,
                        c.stroke_width(2),
                    ))?
                    .label(label.to_string())
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2))
                    });
            }
            for s in series {
                let c = s.colour;
                chart
                    .draw_series(LineSeries::new(
                        s.points.iter().copied().filter(|&(x, y)| {
                            x.is_finite() && y.is_finite() && (!log_y || y > 0.0)
                        }),
                        c.stroke_width(2),
                    ))?
                    .label(s.label.clone())
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 20, y)], c.stroke_width(3))
                    });
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .position(SeriesLabelPosition::UpperRight)
                .draw()?;
        }};
    }
    macro_rules! builder {
        () => {
            ChartBuilder::on(&root)
                .caption(title, ("sans-serif", 22))
                .margin(15)
                .x_label_area_size(45)
                .y_label_area_size(70)
        };
    }
    if log_y {
        let (lo, hi) = (ymin.max(ymax * 1e-3).max(1e-9) / 1.5, ymax * 1.5);
        body!(
            builder!().build_cartesian_2d(xmin..xmax, (lo..hi).log_scale())?,
            lo
        );
    } else {
        let pad = 0.05 * (ymax - ymin);
        let lo = if ymin >= 0.0 { 0.0 } else { ymin - pad };
        body!(
            builder!().build_cartesian_2d(xmin..xmax, lo..ymax + pad)?,
            lo
        );
    }
    root.present()
        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
pub fn lines(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    log_y: bool,
    hlines: &[(f64, &str)],
    shade: &[(f64, f64)],
) -> Result<()> {
    draw_lines(path, title, x_label, y_label, series, log_y, hlines, shade)
        .map_err(picture_error(path))
}

/// Grouped bars on a logarithmic axis: `groups[g].1[k]` is bar k of group g.
#[allow(clippy::too_many_arguments)]
fn draw_log_bars(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    categories: &[String],
    groups: &[(String, Vec<f64>)],
    floor: f64,
    notes: &[String],
) -> DrawResult {
    register_font();
    let root = BitMapBackend::new(path, (1100, 650)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(650 - 22 * notes.len() as u32 - 10);
    let ymax = groups
        .iter()
        .flat_map(|g| g.1.iter())
        .fold(floor * 10.0, |a, &b| a.max(b))
        * 3.0;
    let n = categories.len();
    let mut chart = ChartBuilder::on(&top)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..n as f64, (floor..ymax).log_scale())?;
    let labels = categories.to_vec();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n * 2 + 1)
        .x_label_formatter(&|x| {
            let k = (x - 0.5).round();
            if (x - 0.5 - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < labels.len() {
                labels[k as usize].clone()
            } else {
                String::new()
            }
        })
        .y_label_formatter(&|v: &f64| format!("{v:.0e}"))
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 17))
        .draw()?;
    let width = 0.8 / groups.len() as f64;
    for (g, (label, values)) in groups.iter().enumerate() {
        let c = PALETTE[g % PALETTE.len()];
        chart
            .draw_series(values.iter().enumerate().map(|(k, &v)| {
                let x = k as f64 + 0.1 + g as f64 * width;
                Rectangle::new([(x, floor), (x + width * 0.9, v.max(floor))], c.filled())
            }))?
            .label(label.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], c.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()?;
    for (k, note) in notes.iter().enumerate() {
        bottom.draw(&Text::new(
            note.clone(),
            (20, 4 + 22 * k as i32),
            ("sans-serif", 16).into_font(),
        ))?;
    }
    root.present()
        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
pub fn log_bars(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    categories: &[String],
    groups: &[(String, Vec<f64>)],
    floor: f64,
    notes: &[String],
) -> Result<()> {
    draw_log_bars(
        path, title, x_label, y_label, categories, groups, floor, notes,
    )
    .map_err(picture_error(path))
}
