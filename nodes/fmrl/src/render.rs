//! Pictures of a serve: the field seen from above with the ball's path and both paddles
//! (PNG or SVG), or an animated GIF of the serve tick by tick.

use std::path::Path;

use anyhow::{bail, Context};
use fmrl_core::pong::{PongConfig, PongState};
use plotters::coord::Shift;
use plotters::prelude::*;

/// Pixels per field unit.
const SCALE: f64 = 500.0;
/// Ticks per GIF frame, and the frame delay.
const TICKS_PER_FRAME: usize = 2;
const FRAME_MS: u32 = 40;

fn px(config: &PongConfig, x: f32, y: f32) -> (i32, i32) {
    let h = f64::from(config.height) * SCALE;
    ((f64::from(x) * SCALE) as i32 + 20, (h - f64::from(y) * SCALE) as i32 + 20)
}

fn draw_frame<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    config: &PongConfig,
    states: &[PongState],
    upto: usize,
    caption: &str,
) -> anyhow::Result<()> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("drawing failed: {e}");
    area.fill(&WHITE).map_err(err)?;
    let (x0, y0) = px(config, 0.0, config.height);
    let (x1, y1) = px(config, config.width, 0.0);
    area.draw(&Rectangle::new([(x0, y0), (x1, y1)], BLACK.stroke_width(2))).map_err(err)?;
    let path: Vec<(i32, i32)> =
        states[..=upto].iter().map(|s| px(config, s.ball_x, s.ball_y)).collect();
    area.draw(&PathElement::new(path, BLUE.mix(0.5).stroke_width(2))).map_err(err)?;
    let s = &states[upto];
    let paddle = |x: f32, y: f32, color: RGBColor| {
        let (a, b) = (
            px(config, x - config.paddle_half_width, y),
            px(config, x + config.paddle_half_width, y),
        );
        Rectangle::new([(a.0, a.1 - 4), (b.0, b.1 + 4)], color.filled())
    };
    area.draw(&paddle(s.paddle_x, 0.0, RGBColor(0, 140, 0))).map_err(err)?;
    area.draw(&paddle(s.opponent_x, config.height, RGBColor(160, 0, 0))).map_err(err)?;
    area.draw(&Circle::new(px(config, s.ball_x, s.ball_y), 6, BLUE.filled())).map_err(err)?;
    let text = format!("{caption}  tick {}", s.step);
    area.draw(&Text::new(text, (24, 2), ("sans-serif", 16).into_font())).map_err(err)?;
    Ok(())
}

/// Renders `states` (a serve, first to last) to `out`: `.png` or `.svg` shows the whole path
/// and the final positions, `.gif` animates it.
pub fn render(
    config: &PongConfig,
    states: &[PongState],
    caption: &str,
    out: &Path,
) -> anyhow::Result<()> {
    if states.is_empty() {
        bail!("nothing to render: the serve has no state");
    }
    crate::plot::ensure_font()?;
    let size = (
        (f64::from(config.width) * SCALE) as u32 + 40,
        (f64::from(config.height) * SCALE) as u32 + 40,
    );
    let ext = out.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    let last = states.len() - 1;
    match ext.as_str() {
        "svg" => {
            let area = SVGBackend::new(out, size).into_drawing_area();
            draw_frame(&area, config, states, last, caption)?;
            area.present().with_context(|| format!("cannot write {}", out.display()))?;
        }
        "png" => {
            let area = BitMapBackend::new(out, size).into_drawing_area();
            draw_frame(&area, config, states, last, caption)?;
            area.present().with_context(|| format!("cannot write {}", out.display()))?;
        }
        "gif" => {
            let area = BitMapBackend::gif(out, size, FRAME_MS)
                .with_context(|| format!("cannot write {}", out.display()))?
                .into_drawing_area();
            let mut t = 0;
            loop {
                draw_frame(&area, config, states, t.min(last), caption)?;
                area.present().with_context(|| format!("cannot write {}", out.display()))?;
                if t >= last {
                    break;
                }
                t += TICKS_PER_FRAME;
            }
        }
        _ => bail!("'{}': the picture must end in .png, .svg or .gif", out.display()),
    }
    Ok(())
}
