//! The screen of `fmrl watch` (ratatui): the learner's progress and the certification with
//! its map above, the nodes and the topics in the middle, the last warnings below. `q`, Esc
//! or Ctrl-C quits. Log lines are held while the screen is up and printed after it closes.

use std::time::Duration;

use fmrl_core::certify::search::Status;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Rectangle};
use ratatui::widgets::{Block, Borders, Cell, Paragraph, Row, Table};
use ratatui::{DefaultTerminal, Frame};

use super::model::{Dashboard, Snapshot};

/// The terminal while the dashboard is drawn on it.
pub struct Screen {
    terminal: DefaultTerminal,
    title: String,
    _held: crate::logging::HeldLogs,
}

impl Screen {
    /// Takes over the terminal (raw mode, alternate screen).
    pub fn open(
        output: &crate::logging::Output,
        domain: u16,
        namespace: &str,
    ) -> anyhow::Result<Screen> {
        anyhow::ensure!(
            std::io::IsTerminal::is_terminal(&std::io::stdout()),
            "fmrl watch draws on a terminal: run it in one, or use --json --duration S"
        );
        let held = output.hold_logs();
        let terminal = ratatui::try_init()?;
        let title = format!(" fmrl watch: {namespace} on domain {domain} (q quits) ");
        Ok(Screen { terminal, title, _held: held })
    }

    /// Draws the dashboard; false once the user asked to quit.
    pub fn draw(&mut self, dashboard: &mut Dashboard) -> anyhow::Result<bool> {
        while event::poll(Duration::ZERO)? {
            if let Event::Key(key) = event::read()? {
                let ctrl_c =
                    key.code == KeyCode::Char('c') && key.modifiers.contains(KeyModifiers::CONTROL);
                if key.kind == KeyEventKind::Press
                    && (matches!(key.code, KeyCode::Char('q') | KeyCode::Esc) || ctrl_c)
                {
                    return Ok(false);
                }
            }
        }
        let snapshot = dashboard.snapshot(std::time::Instant::now());
        let title = self.title.clone();
        self.terminal.draw(|f| frame(f, &title, &snapshot, dashboard))?;
        Ok(true)
    }
}

impl Drop for Screen {
    fn drop(&mut self) {
        ratatui::restore();
    }
}

fn block(title: &str) -> Block<'_> {
    Block::default().borders(Borders::ALL).title(title)
}

fn frame(f: &mut Frame, title: &str, s: &Snapshot, dashboard: &Dashboard) {
    let outer = block(title);
    let area = outer.inner(f.area());
    f.render_widget(outer, f.area());
    let [top, middle, bottom] = Layout::vertical([
        Constraint::Length(12),
        Constraint::Min(6),
        Constraint::Length(2 + super::model::WARNINGS_KEPT as u16),
    ])
    .areas(area);
    let [progress, certification, map] = Layout::horizontal([
        Constraint::Percentage(35),
        Constraint::Percentage(30),
        Constraint::Percentage(35),
    ])
    .areas(top);
    f.render_widget(Paragraph::new(progress_lines(s)).block(block(" pipeline ")), progress);
    f.render_widget(
        Paragraph::new(certification_lines(s)).block(block(" certification ")),
        certification,
    );
    draw_map(f, map, dashboard);
    let [nodes, topics] =
        Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(middle);
    draw_nodes(f, nodes, s);
    draw_topics(f, topics, s);
    draw_warnings(f, bottom, s);
}

fn progress_lines(s: &Snapshot) -> Vec<Line<'static>> {
    let field = |k: &str, v: String| {
        Line::from(vec![
            Span::styled(format!("{k:<12}"), Style::new().fg(Color::Gray)),
            Span::raw(v),
        ])
    };
    let mut lines = Vec::new();
    match &s.status {
        None => lines.push(Line::from("no pipeline_status yet")),
        Some(st) => {
            lines.push(field("phase", st.phase.clone()));
            lines.push(field("iteration", st.iteration.to_string()));
            lines.push(field("policy", format!("version {}", st.policy_version)));
            lines.push(field("labels", format!("{} in D", st.labels)));
            lines.push(field("env steps", st.env_steps.to_string()));
            let rate = match st.validation_miss_rate.is_finite() {
                true => format!("{:.4}%", 100.0 * st.validation_miss_rate),
                false => "not yet".into(),
            };
            lines.push(field("validation", rate));
            if !st.detail.is_empty() {
                lines.push(field("waiting for", st.detail.clone()));
            }
        }
    }
    lines.push(field("misses", format!("{} of {} serves seen", s.misses, s.serves)));
    lines.push(field("watching", format!("{:.0} s", s.watching_s)));
    lines
}

fn certification_lines(s: &Snapshot) -> Vec<Line<'static>> {
    let Some(c) = &s.certification else { return vec![Line::from("not started")] };
    vec![
        Line::from(format!("policy version {}", c.policy_version)),
        Line::from(format!("{} results", c.results)),
        Line::from(Span::styled(
            format!("certified {:.4}% ({} boxes)", 100.0 * c.certified_fraction, c.certified_boxes),
            Style::new().fg(Color::Green),
        )),
        Line::from(Span::styled(
            format!("failing {:.6}% ({} boxes)", 100.0 * c.failing_fraction, c.failing_boxes),
            Style::new().fg(Color::Red),
        )),
        Line::from(format!("open {} boxes (cut further)", c.open_boxes)),
    ]
}

/// The decided boxes projected on ball x0 (across) and vx (up).
fn draw_map(f: &mut Frame, area: Rect, dashboard: &Dashboard) {
    let b = dashboard.space().bounds;
    let boxes = dashboard.map_boxes();
    let canvas = Canvas::default()
        .block(block(" map: x0 across, vx up "))
        .x_bounds([f64::from(b.lo[0]), f64::from(b.hi[0])])
        .y_bounds([f64::from(b.lo[1]), f64::from(b.hi[1])])
        .paint(move |ctx| {
            for (serves, status) in boxes {
                let color = match status {
                    Status::Certified => Color::Green,
                    Status::Failing => Color::Red,
                    Status::Open => Color::Yellow,
                };
                ctx.draw(&Rectangle {
                    x: f64::from(serves.lo[0]),
                    y: f64::from(serves.lo[1]),
                    width: f64::from(serves.hi[0] - serves.lo[0]),
                    height: f64::from(serves.hi[1] - serves.lo[1]),
                    color,
                });
            }
        });
    f.render_widget(canvas, area);
}

fn rate(hz: f64) -> String {
    format!("{hz:.1}/s")
}

fn draw_nodes(f: &mut Frame, area: Rect, s: &Snapshot) {
    let rows = s.nodes.iter().map(|n| {
        let (state, color) = match n.alive {
            true => ("alive", Color::Green),
            false => ("gone", Color::Red),
        };
        Row::new(vec![
            Cell::from(n.name.clone()),
            Cell::from(state).style(Style::new().fg(color)),
            Cell::from(n.messages.to_string()),
            Cell::from(rate(n.rate_hz)),
        ])
    });
    let table = Table::new(
        rows,
        [
            Constraint::Min(24),
            Constraint::Length(6),
            Constraint::Length(10),
            Constraint::Length(10),
        ],
    )
    .header(
        Row::new(["node", "state", "messages", "rate"])
            .style(Style::new().add_modifier(Modifier::BOLD)),
    )
    .block(block(" nodes "));
    f.render_widget(table, area);
}

fn draw_topics(f: &mut Frame, area: Rect, s: &Snapshot) {
    let rows = s
        .topics
        .iter()
        .map(|t| Row::new(vec![t.name.clone(), t.messages.to_string(), rate(t.rate_hz)]));
    let table =
        Table::new(rows, [Constraint::Min(28), Constraint::Length(10), Constraint::Length(10)])
            .header(
                Row::new(["topic", "messages", "rate"])
                    .style(Style::new().add_modifier(Modifier::BOLD)),
            )
            .block(block(" topics "));
    f.render_widget(table, area);
}

fn draw_warnings(f: &mut Frame, area: Rect, s: &Snapshot) {
    let lines: Vec<Line> = match s.warnings.is_empty() {
        true => vec![Line::from("none")],
        false => s
            .warnings
            .iter()
            .map(|w| {
                let color = if w.level == "WARN" { Color::Yellow } else { Color::Red };
                Line::from(vec![
                    Span::styled(format!("{} ", w.level), Style::new().fg(color)),
                    Span::raw(format!("[{}] {}", w.logger, w.message)),
                ])
            })
            .collect(),
    };
    f.render_widget(Paragraph::new(lines).block(block(" /rosout warnings ")), area);
}
