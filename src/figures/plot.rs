//! Drawing a figure the way the paper does: lines for theory (solid / dashed), symbols for MD
//! (circles α = 0.95, triangles α = 0.8; open φ = 0.1, filled φ = 0.2) with error bars, axis
//! labels and a legend; written as SVG and PNG (plotters).

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Dash {
    Solid,
    Dashed,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    Circle,
    Triangle,
    Square,
}

#[derive(Clone, Debug)]
pub struct Line {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub dash: Dash,
    pub color: RGBColor,
}

#[derive(Clone, Debug)]
pub struct Markers {
    pub label: String,
    /// (x, y, error)
    pub points: Vec<(f64, f64, f64)>,
    pub shape: Shape,
    pub filled: bool,
    pub color: RGBColor,
}

#[derive(Clone, Debug, Default)]
pub struct Figure {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_x: bool,
    pub lines: Vec<Line>,
    pub markers: Vec<Markers>,
}

const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Register a sans-serif font for text layout (SVG) and rasterising (PNG). The font is read from
/// `GRANMIX_FONT` or the usual DejaVu locations (Debian's fonts-dejavu-core).
fn ensure_font() -> anyhow::Result<()> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    let r = DONE.get_or_init(|| {
        let env = std::env::var("GRANMIX_FONT").ok();
        let candidates = env.iter().map(String::as_str).chain(FONT_PATHS);
        for p in candidates {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                return plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                    .map_err(|_| format!("{p} is not a usable font"));
            }
        }
        Err(format!(
            "no font found for the plots: install Debian's fonts-dejavu-core or set GRANMIX_FONT to a .ttf file (looked in {})",
            FONT_PATHS.join(", ")
        ))
    });
    r.clone().map_err(|e| anyhow::anyhow!(e))
}

/// A tick label with no more digits than it needs.
fn tick(v: f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

fn tx(f: &Figure, x: f64) -> f64 {
    if f.log_x {
        x.log10()
    } else {
        x
    }
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, f: &Figure) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let xs = f
        .lines
        .iter()
        .flat_map(|l| l.points.iter().map(|p| p.0))
        .chain(f.markers.iter().flat_map(|m| m.points.iter().map(|p| p.0)));
    let ys = f.lines.iter().flat_map(|l| l.points.iter().map(|p| p.1)).chain(
        f.markers
            .iter()
            .flat_map(|m| m.points.iter().flat_map(|p| [p.1 - p.2, p.1 + p.2])),
    );
    let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in xs {
        let x = tx(f, x);
        x0 = x0.min(x);
        x1 = x1.max(x);
    }
    let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
    for y in ys.filter(|y| y.is_finite()) {
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let pad_x = 0.03 * (x1 - x0).max(1e-9);
    let pad_y = 0.08 * (y1 - y0).max(1e-3);
    let log = f.log_x;
    let mut chart = ChartBuilder::on(&root)
        .caption(&f.title, ("sans-serif", 22))
        .margin(18)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d((x0 - pad_x)..(x1 + pad_x), (y0 - pad_y)..(y1 + pad_y))
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(f.x_label.as_str())
        .y_desc(f.y_label.as_str())
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 18))
        .x_label_formatter(&|v: &f64| tick(if log { 10f64.powf(*v) } else { *v }))
        .y_label_formatter(&|v: &f64| format!("{v:.2}"))
        .draw()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    for l in &f.lines {
        let pts: Vec<(f64, f64)> = l.points.iter().map(|&(x, y)| (tx(f, x), y)).collect();
        let style = ShapeStyle::from(&l.color).stroke_width(2);
        let color = l.color;
        let dash = l.dash;
        let anno = match l.dash {
            Dash::Solid => chart.draw_series(LineSeries::new(pts, style)),
            Dash::Dashed => chart.draw_series(DashedLineSeries::new(pts, 8, 5, style)),
        }
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        anno.label(l.label.as_str()).legend(move |(x, y)| {
            let s = ShapeStyle::from(&color).stroke_width(2);
            match dash {
                Dash::Solid => PathElement::new(vec![(x, y), (x + 24, y)], s),
                Dash::Dashed => PathElement::new(vec![(x, y), (x + 9, y)], s),
            }
        });
    }
    for m in &f.markers {
        let color = m.color;
        let style = if m.filled {
            ShapeStyle::from(&color).filled()
        } else {
            ShapeStyle::from(&color).stroke_width(2)
        };
        let pts: Vec<(f64, f64, f64)> = m.points.iter().map(|&(x, y, e)| (tx(f, x), y, e)).collect();
        chart
            .draw_series(
                pts.iter()
                    .map(|&(x, y, e)| ErrorBar::new_vertical(x, y - e, y, y + e, ShapeStyle::from(&color), 8)),
            )
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        // Circles and squares from plotters; triangles as polygons (filled) or closed outlines
        // (open), since plotters' triangle marker is always filled.
        let tri = [(0, -9), (8, 5), (-8, 5), (0, -9)];
        let label = m.label.as_str();
        let err = |e| anyhow::anyhow!("{e:?}");
        match (m.shape, m.filled) {
            (Shape::Circle, _) => {
                chart
                    .draw_series(pts.iter().map(|&(x, y, _)| Circle::new((x, y), 6, style)))
                    .map_err(err)?
                    .label(label)
                    .legend(move |(x, y)| Circle::new((x + 12, y), 6, style));
            }
            (Shape::Square, _) => {
                chart
                    .draw_series(
                        pts.iter()
                            .map(|&(x, y, _)| EmptyElement::at((x, y)) + Rectangle::new([(-5, -5), (5, 5)], style)),
                    )
                    .map_err(err)?
                    .label(label)
                    .legend(move |(x, y)| Rectangle::new([(x + 7, y - 5), (x + 17, y + 5)], style));
            }
            (Shape::Triangle, true) => {
                chart
                    .draw_series(
                        pts.iter()
                            .map(|&(x, y, _)| EmptyElement::at((x, y)) + Polygon::new(tri.to_vec(), style)),
                    )
                    .map_err(err)?
                    .label(label)
                    .legend(move |(x, y)| {
                        Polygon::new(tri.iter().map(|&(a, b)| (x + 12 + a, y + b)).collect::<Vec<_>>(), style)
                    });
            }
            (Shape::Triangle, false) => {
                chart
                    .draw_series(
                        pts.iter()
                            .map(|&(x, y, _)| EmptyElement::at((x, y)) + PathElement::new(tri.to_vec(), style)),
                    )
                    .map_err(err)?
                    .label(label)
                    .legend(move |(x, y)| {
                        PathElement::new(tri.iter().map(|&(a, b)| (x + 12 + a, y + b)).collect::<Vec<_>>(), style)
                    });
            }
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    root.present().map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok(())
}

/// Write `stem.svg` and `stem.png`.
pub fn write(f: &Figure, stem: &Path) -> anyhow::Result<()> {
    ensure_font()?;
    let size = (900, 640);
    let svg = stem.with_extension("svg");
    draw(SVGBackend::new(&svg, size).into_drawing_area(), f)?;
    let png = stem.with_extension("png");
    draw(BitMapBackend::new(&png, size).into_drawing_area(), f)?;
    Ok(())
}
