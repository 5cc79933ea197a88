//! Logging for the command line: `tracing` to stderr, drawn around any live progress bars so
//! log lines and bars do not overwrite each other.

use std::io::{IsTerminal, Write};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use tracing_subscriber::{fmt::MakeWriter, EnvFilter};

/// Where progress bars are drawn; log lines suspend them while they print.
#[derive(Clone)]
pub struct Output {
    bars: MultiProgress,
}

/// A writer that prints to stderr with the progress bars hidden.
pub struct SuspendedStderr {
    bars: MultiProgress,
}

/// Log output held while a full-screen view is drawn (`None`: not held).
static HELD: std::sync::Mutex<Option<Vec<u8>>> = std::sync::Mutex::new(None);
/// Most log bytes held; later lines are dropped.
const HELD_BYTES: usize = 1 << 20;

/// While it lives, log lines are held instead of written over a full-screen view; dropped,
/// it prints them.
pub struct HeldLogs;

impl Drop for HeldLogs {
    fn drop(&mut self) {
        let held = HELD.lock().unwrap_or_else(|e| e.into_inner()).take();
        if let Some(bytes) = held {
            let _ = std::io::stderr().write_all(&bytes);
        }
    }
}

impl Write for SuspendedStderr {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if let Some(held) = HELD.lock().unwrap_or_else(|e| e.into_inner()).as_mut() {
            if held.len() + buf.len() <= HELD_BYTES {
                held.extend_from_slice(buf);
            }
            return Ok(buf.len());
        }
        self.bars.suspend(|| std::io::stderr().write_all(buf))?;
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

impl<'a> MakeWriter<'a> for Output {
    type Writer = SuspendedStderr;
    fn make_writer(&'a self) -> SuspendedStderr {
        SuspendedStderr { bars: self.bars.clone() }
    }
}

impl Output {
    /// Starts logging at `level` (a `tracing` filter such as `info` or `fmrl=debug`), by the rule
    /// the nodes follow ([`fmrl_node::node::log_filter`]). Progress bars are hidden when stderr
    /// is not a terminal or `quiet` is set.
    pub fn init(level: Option<&str>, quiet: bool) -> anyhow::Result<Output> {
        let bars = MultiProgress::new();
        if quiet {
            bars.set_draw_target(ProgressDrawTarget::hidden());
        }
        let output = Output { bars };
        let level = fmrl_node::node::log_filter(level, std::env::var("RUST_LOG").ok().as_deref());
        let filter = EnvFilter::try_new(&level)
            .map_err(|e| anyhow::anyhow!("invalid log level '{level}': {e}"))?;
        tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(output.clone())
            .with_target(false)
            .with_ansi(std::io::stderr().is_terminal())
            .init();
        Ok(output)
    }

    /// Holds log lines until the guard is dropped (for a full-screen view).
    pub fn hold_logs(&self) -> HeldLogs {
        *HELD.lock().unwrap_or_else(|e| e.into_inner()) = Some(Vec::new());
        HeldLogs
    }

    /// A line of progress with no total: elapsed time and a message.
    pub fn spinner(&self) -> ProgressBar {
        let style = ProgressStyle::with_template("{spinner} [{elapsed_precise}] {wide_msg}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner());
        self.bars.add(ProgressBar::new_spinner().with_style(style))
    }

    /// A progress bar counting to `total` in `unit`s.
    pub fn bar(&self, total: u64, unit: &str) -> ProgressBar {
        let style = ProgressStyle::with_template(&format!(
            "{{spinner}} [{{elapsed_precise}}] {{wide_bar}} {{human_pos}}/{{human_len}} {unit} ({{per_sec}}, eta {{eta}}) {{msg}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar());
        self.bars.add(ProgressBar::new(total).with_style(style))
    }
}
