//! Charts (SVG and PNG) with plotters. Text is drawn with a system TrueType font (DejaVu Sans,
//! Debian's fonts-dejavu-core), loaded once at run time.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{anyhow, Context};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

const FONT_CANDIDATES: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Registers the chart font once; an error says which package provides it.
pub fn ensure_font() -> anyhow::Result<()> {
    static LOADED: OnceLock<Result<(), String>> = OnceLock::new();
    LOADED
        .get_or_init(|| {
            let path = FONT_CANDIDATES.iter().find(|p| Path::new(p).exists()).ok_or_else(|| {
                "no DejaVu Sans font found for chart text (install Debian's fonts-dejavu-core)"
                    .to_string()
            })?;
            let bytes = std::fs::read(path).map_err(|e| format!("cannot read font {path}: {e}"))?;
            register_font("sans-serif", FontStyle::Normal, Box::leak(bytes.into_boxed_slice()))
                .map_err(|_| format!("{path} is not a usable TrueType font"))
        })
        .clone()
        .map_err(|e| anyhow!(e))
}

/// One line of a chart.
pub struct Series {
    /// Legend text.
    pub name: String,
    /// `(x, y)` points, `x > 0`.
    pub points: Vec<(f64, f64)>,
    /// Line colour.
    pub color: RGBColor,
}

/// A chart with logarithmic axes; y values below `y_floor` are drawn at `y_floor` (so a zero,
/// which a log axis cannot show, sits on the bottom line).
pub struct LogLogChart<'a> {
    /// Title above the plot.
    pub title: &'a str,
    /// X axis label.
    pub x_label: &'a str,
    /// Y axis label.
    pub y_label: &'a str,
    /// The lines.
    pub series: &'a [Series],
    /// Smallest y drawn.
    pub y_floor: f64,
}

impl LogLogChart<'_> {
    /// Writes the chart as SVG and PNG (1000 x 600).
    pub fn write(&self, svg: &Path, png: &Path) -> anyhow::Result<()> {
        ensure_font()?;
        {
            let root = SVGBackend::new(svg, (1000, 600)).into_drawing_area();
            self.draw(&root).with_context(|| format!("cannot draw {}", svg.display()))?;
            root.present().map_err(|e| anyhow!("cannot write {}: {e}", svg.display()))?;
        }
        let root = BitMapBackend::new(png, (1000, 600)).into_drawing_area();
        self.draw(&root).with_context(|| format!("cannot draw {}", png.display()))?;
        root.present().map_err(|e| anyhow!("cannot write {}: {e}", png.display()))?;
        Ok(())
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> anyhow::Result<()>
    where
        DB::ErrorType: 'static,
    {
        let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing failed: {e}");
        root.fill(&WHITE).map_err(err)?;
        let xs = self.series.iter().flat_map(|s| s.points.iter().map(|p| p.0)).filter(|x| *x > 0.0);
        let (lo, hi) = xs.fold((f64::INFINITY, 0.0f64), |(lo, hi), x| (lo.min(x), hi.max(x)));
        let (lo, hi) = if lo.is_finite() { (lo / 2.0, hi * 2.0) } else { (1.0, 10.0) };
        let y_max =
            self.series.iter().flat_map(|s| s.points.iter().map(|p| p.1)).fold(0.0f64, f64::max);
        let y_max = (y_max * 1.1).max(1.0);
        let mut chart = ChartBuilder::on(root)
            .caption(self.title, ("sans-serif", 24))
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d((lo..hi).log_scale(), (self.y_floor..y_max).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(self.x_label)
            .y_desc(self.y_label)
            .x_label_formatter(&|x| format!("{x:.0e}"))
            .y_label_formatter(&|y| format!("{y}"))
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(err)?;
        for s in self.series {
            let color = s.color;
            let floor = self.y_floor;
            let points: Vec<(f64, f64)> =
                s.points.iter().filter(|p| p.0 > 0.0).map(|&(x, y)| (x, y.max(floor))).collect();
            chart
                .draw_series(LineSeries::new(points.clone(), color.stroke_width(2)))
                .map_err(err)?
                .label(s.name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            chart
                .draw_series(points.into_iter().map(|p| Circle::new(p, 4, color.filled())))
                .map_err(err)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerMiddle)
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(err)?;
        Ok(())
    }
}

/// A pair of ball positions: an expert state and its counterexample.
pub struct BallPair {
    /// Expert state's ball position.
    pub expert: (f64, f64),
    /// Counterexample's ball position.
    pub perturbed: (f64, f64),
    /// Colour by class.
    pub color: RGBColor,
}

/// The paper's figures 1 and 2: pairs of ball positions on the field where the policy's actions
/// differ, each pair joined by a line, with a legend of classes.
pub fn field_pairs(
    title: &str,
    pairs: &[BallPair],
    legend: &[(&str, RGBColor)],
    svg: &Path,
    png: &Path,
) -> anyhow::Result<()> {
    ensure_font()?;
    {
        let root = SVGBackend::new(svg, (800, 860)).into_drawing_area();
        draw_field(&root, title, pairs, legend)
            .with_context(|| format!("cannot draw {}", svg.display()))?;
        root.present().map_err(|e| anyhow!("cannot write {}: {e}", svg.display()))?;
    }
    let root = BitMapBackend::new(png, (800, 860)).into_drawing_area();
    draw_field(&root, title, pairs, legend)
        .with_context(|| format!("cannot draw {}", png.display()))?;
    root.present().map_err(|e| anyhow!("cannot write {}: {e}", png.display()))?;
    Ok(())
}

fn draw_field<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    pairs: &[BallPair],
    legend: &[(&str, RGBColor)],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing failed: {e}");
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 20))
        .margin(20)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..1.0f64, 0.0..1.0f64)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("ball x (field units)")
        .y_desc("ball y (0 = the agent's paddle line)")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    for p in pairs {
        let c = p.color;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![p.expert, p.perturbed],
                c.stroke_width(2),
            )))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(Circle::new(p.expert, 6, c.stroke_width(2))))
            .map_err(err)?;
        chart.draw_series(std::iter::once(Circle::new(p.perturbed, 4, c.filled()))).map_err(err)?;
    }
    for (name, color) in legend {
        let color = *color;
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
            .map_err(err)?
            .label(*name)
            .legend(move |(x, y)| Circle::new((x + 10, y), 5, color.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    Ok(())
}
