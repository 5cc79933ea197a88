//! The map of a certificate: the region's `x0`-`vx` plane in four bands of `vy`, each cell
//! red where any box over it is failing, else shaded from grey (open) to green by the share of
//! its volume (over every paddle start and the band's `vy`) that is certified; every failing
//! serve is circled so that a tiny failing region shows.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context};
use fmrl_core::certify::cert::{narrow, Certificate};
use fmrl_core::certify::search::Status;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plot::ensure_font;

const PANELS: usize = 4;
const COLUMNS: usize = 150;
const ROWS: usize = 100;
const CERTIFIED: RGBColor = RGBColor(120, 190, 120);
const OPEN: RGBColor = RGBColor(170, 170, 170);
const FAILING: RGBColor = RGBColor(215, 40, 40);

/// Writes the map to `path`: PNG or SVG by extension, both (`.png` and `.svg`) otherwise.
pub fn write(cert: &Certificate, path: &Path) -> anyhow::Result<Vec<PathBuf>> {
    ensure_font()?;
    let targets: Vec<PathBuf> = match path.extension().and_then(|e| e.to_str()) {
        Some("png") | Some("svg") => vec![path.to_path_buf()],
        _ => vec![path.with_extension("png"), path.with_extension("svg")],
    };
    let grid = Grid::new(cert);
    for target in &targets {
        let size = (1200, 900);
        let result = if target.extension().and_then(|e| e.to_str()) == Some("svg") {
            let root = SVGBackend::new(target, size).into_drawing_area();
            draw(&root, cert, &grid)
                .and_then(|()| root.present().map_err(|e| anyhow!("drawing failed: {e}")))
        } else {
            let root = BitMapBackend::new(target, size).into_drawing_area();
            draw(&root, cert, &grid)
                .and_then(|()| root.present().map_err(|e| anyhow!("drawing failed: {e}")))
        };
        result
            .with_context(|| format!("cannot draw the certificate map '{}'", target.display()))?;
    }
    Ok(targets)
}

/// Per panel and cell: certified volume, total volume, and whether a failing box lies over it.
struct Grid {
    cells: Vec<Vec<(f64, f64, bool)>>,
    /// `vy` range per panel.
    bands: Vec<[f64; 2]>,
    failing: Vec<(usize, f64, f64)>,
}

impl Grid {
    fn new(cert: &Certificate) -> Grid {
        let space = &cert.header.region;
        let span = |d: usize| (space.lo[d], space.hi[d]);
        let (vy_lo, vy_hi) = span(2);
        let bands: Vec<[f64; 2]> = (0..PANELS)
            .map(|i| {
                let t = |k: usize| vy_lo + (vy_hi - vy_lo) * k as f64 / PANELS as f64;
                [t(i), t(i + 1)]
            })
            .collect();
        let mut cells = vec![vec![(0.0, 0.0, false); COLUMNS * ROWS]; PANELS];
        let (x_lo, x_hi) = span(0);
        let (v_lo, v_hi) = span(1);
        let (cw, rh) = ((x_hi - x_lo) / COLUMNS as f64, (v_hi - v_lo) / ROWS as f64);
        let column = |x: f64| (((x - x_lo) / cw).max(0.0) as usize).min(COLUMNS - 1);
        let row = |v: f64| (((v - v_lo) / rh).max(0.0) as usize).min(ROWS - 1);
        let overlap = |a0: f64, a1: f64, b0: f64, b1: f64| (a1.min(b1) - a0.max(b0)).max(0.0);
        let mut failing = Vec::new();
        for line in &cert.boxes {
            let b = narrow(&line.lo, &line.hi);
            // Each box as the real cell it stands for (up to the f32 after its upper end).
            let hi = b.hi.map(|v| f64::from(v.next_up()));
            let lo = b.lo.map(f64::from);
            for (p, band) in bands.iter().enumerate() {
                let in_band = overlap(lo[2], hi[2], band[0], band[1]) * (hi[3] - lo[3]);
                if in_band <= 0.0 {
                    continue;
                }
                for c in column(lo[0])..=column(hi[0]) {
                    let cx = x_lo + c as f64 * cw;
                    let wx = overlap(lo[0], hi[0], cx, cx + cw);
                    for r in row(lo[1])..=row(hi[1]) {
                        let ry = v_lo + r as f64 * rh;
                        let volume = wx * overlap(lo[1], hi[1], ry, ry + rh) * in_band;
                        let cell = &mut cells[p][r * COLUMNS + c];
                        cell.1 += volume;
                        match line.status {
                            Status::Certified => cell.0 += volume,
                            Status::Failing => cell.2 = true,
                            Status::Open => {}
                        }
                    }
                }
            }
            if let Some(s) = line.serve {
                let p = bands.iter().position(|b| s[2] <= b[1]).unwrap_or(PANELS - 1);
                failing.push((p, s[0], s[1]));
            }
        }
        Grid { cells, bands, failing }
    }
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    cert: &Certificate,
    grid: &Grid,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing failed: {e}");
    root.fill(&WHITE).map_err(err)?;
    let h = &cert.header;
    let title = format!(
        "{}: {:.7} certified, {:.2e} failing, {:.2e} open ({} boxes)",
        if h.region == h.serve_space { "serve space" } else { "region" },
        h.fractions.certified,
        h.fractions.failing,
        h.fractions.open,
        h.counts.total()
    );
    let (top, body) = root.split_vertically(50);
    top.titled(&title, ("sans-serif", 22)).map_err(err)?;
    let space = &h.region;
    let panels = body.split_evenly((2, 2));
    for (p, area) in panels.iter().enumerate() {
        let band = grid.bands[p];
        let mut chart = ChartBuilder::on(area)
            .caption(format!("vy in [{:.5}, {:.5}]", band[0], band[1]), ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(space.lo[0]..space.hi[0], space.lo[1]..space.hi[1])
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("ball x0")
            .y_desc("ball vx")
            .label_style(("sans-serif", 12))
            .disable_mesh()
            .draw()
            .map_err(err)?;
        let cw = (space.hi[0] - space.lo[0]) / COLUMNS as f64;
        let rh = (space.hi[1] - space.lo[1]) / ROWS as f64;
        for r in 0..ROWS {
            // Runs of one colour in a row become one rectangle (a small SVG).
            let colour = |c: usize| {
                let (certified, total, failing) = grid.cells[p][r * COLUMNS + c];
                if failing {
                    return FAILING;
                }
                let share = if total > 0.0 { (certified / total).clamp(0.0, 1.0) } else { 0.0 };
                let mix = |a: u8, b: u8| {
                    (f64::from(a) + (f64::from(b) - f64::from(a)) * share).round() as u8
                };
                RGBColor(
                    mix(OPEN.0, CERTIFIED.0),
                    mix(OPEN.1, CERTIFIED.1),
                    mix(OPEN.2, CERTIFIED.2),
                )
            };
            let mut c = 0;
            while c < COLUMNS {
                let color = colour(c);
                let mut end = c + 1;
                while end < COLUMNS && colour(end) == color {
                    end += 1;
                }
                let x0 = space.lo[0] + c as f64 * cw;
                let x1 = space.lo[0] + end as f64 * cw;
                let y0 = space.lo[1] + r as f64 * rh;
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(x0, y0), (x1, y0 + rh)],
                        color.filled(),
                    )))
                    .map_err(err)?;
                c = end;
            }
        }
        let marks = grid
            .failing
            .iter()
            .filter(|f| f.0 == p)
            .map(|f| Circle::new((f.1, f.2), 6, FAILING.stroke_width(2)));
        chart.draw_series(marks).map_err(err)?;
    }
    Ok(())
}
