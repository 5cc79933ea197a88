//! Log records on `/rosout` (rcl_interfaces/msg/Log), as rclcpp publishes them: every record
//! that passes the node's log filter goes to stderr and to `/rosout`, under the node's logger
//! name (its fully qualified name with dots: `/fmrl/pair_0/pong_sim` logs as
//! `fmrl.pair_0.pong_sim`), with level, message and structured fields, source file, module and
//! line, and the node's clock as the stamp (the system clock, or `/clock` under
//! `use_sim_time`).
//!
//! Records are handed to one publishing thread through a bounded queue, so logging never blocks
//! the caller (a reliable write may wait for its window, and a record logged on RustDDS's own
//! event-loop thread must not wait on that loop). A full queue drops the record; the drops are
//! counted on the next record that gets through. The publishing thread's own records (a failed
//! write) are not published again.
//!
//! Records logged before the node exists (argument errors, DDS start-up) reach stderr only:
//! `/rosout` needs the node's participant.

use std::cell::Cell;
use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender};
use std::sync::{Arc, OnceLock};

use ros2_client::builtin_interfaces::Time;
use ros2_client::log::Log;
use ros2_client::rosout::RosoutRaw;
use ros2_client::Node;
use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::layer::{Context, Layer};

/// Records queued for the publishing thread before new ones are dropped.
const QUEUE: usize = 1024;

thread_local! {
    /// Set on the publishing thread: its own records are not published.
    static PUBLISHER_THREAD: Cell<bool> = const { Cell::new(false) };
}

/// Where records go once the node exists.
struct Sink {
    queue: SyncSender<Log>,
    logger: String,
}

/// The `tracing` layer that publishes records on `/rosout`; [`RosoutLayer::attach`] connects it
/// to the node's `/rosout` writer.
#[derive(Clone, Default)]
pub struct RosoutLayer {
    sink: Arc<OnceLock<Sink>>,
    dropped: Arc<AtomicU64>,
    clock: Arc<OnceLock<crate::node::NodeClock>>,
}

/// The logger name rcl gives a node: its fully qualified name, `/` replaced by `.`, without the
/// leading one.
pub fn logger_name(fully_qualified: &str) -> String {
    fully_qualified.trim_start_matches('/').replace('/', ".")
}

/// The rcl_interfaces/msg/Log level of a `tracing` level (rcl has no trace: it logs as debug).
pub fn level_of(level: &Level) -> u8 {
    match *level {
        Level::ERROR => Log::ERROR,
        Level::WARN => Log::WARN,
        Level::INFO => Log::INFO,
        Level::DEBUG | Level::TRACE => Log::DEBUG,
    }
}

impl RosoutLayer {
    /// Stamps the records with `clock` instead of the system clock (`use_sim_time`). A second
    /// call does nothing.
    pub fn follow_clock(&self, clock: crate::node::NodeClock) {
        let _ = self.clock.set(clock);
    }

    /// Starts publishing the records of this process on `node`'s `/rosout` writer, if the node
    /// has one (`--disable-rosout-logs` creates none). A second call does nothing.
    pub fn attach(&self, node: &Node) {
        let writer = node.logging_handle().rosout_writer();
        if writer.is_none() {
            return;
        }
        let (queue, records) = sync_channel::<Log>(QUEUE);
        let sink = Sink { queue, logger: logger_name(&node.fully_qualified_name()) };
        if self.sink.set(sink).is_err() {
            return;
        }
        let spawned = std::thread::Builder::new().name("rosout".into()).spawn(move || {
            PUBLISHER_THREAD.with(|p| p.set(true));
            for record in records {
                if let Some(w) = writer.as_ref() {
                    if let Err(e) = w.publish(record) {
                        tracing::debug!(error = %e, "cannot publish a record on /rosout");
                    }
                }
            }
        });
        if let Err(e) = spawned {
            tracing::warn!(error = %e, "cannot start the /rosout thread; logs go to stderr only");
        }
    }
}

impl<S: Subscriber> Layer<S> for RosoutLayer {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let Some(sink) = self.sink.get() else { return };
        if PUBLISHER_THREAD.with(Cell::get) {
            return;
        }
        let meta = event.metadata();
        let mut text = Text::default();
        event.record(&mut text);
        let dropped = self.dropped.swap(0, Ordering::Relaxed);
        if dropped > 0 {
            let _ = write!(text.fields, " rosout_dropped={dropped}");
        }
        let record = Log {
            stamp: self.clock.get().map_or_else(Time::now, |clock| clock()),
            level: level_of(meta.level()),
            name: sink.logger.clone(),
            msg: format!("{}{}", text.message, text.fields),
            file: meta.file().unwrap_or_default().to_string(),
            function: meta.module_path().unwrap_or(meta.target()).to_string(),
            line: meta.line().unwrap_or(0),
        };
        // Full or closed: the record is dropped, and it and the drops it carried are counted
        // again for the next record that gets through.
        if sink.queue.try_send(record).is_err() {
            self.dropped.fetch_add(dropped + 1, Ordering::Relaxed);
        }
    }
}

/// An event's message and its other fields as ` key=value` pairs, as the stderr format shows
/// them.
#[derive(Default)]
struct Text {
    message: String,
    fields: String,
}

impl Visit for Text {
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.message.push_str(value);
        } else {
            let _ = write!(self.fields, " {}={value}", field.name());
        }
    }

    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.message, "{value:?}");
        } else {
            let _ = write!(self.fields, " {}={value:?}", field.name());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logger_names_and_levels_follow_rcl() {
        assert_eq!(logger_name("/fmrl/pair_0/pong_sim"), "fmrl.pair_0.pong_sim");
        assert_eq!(logger_name("/learner"), "learner");
        assert_eq!(level_of(&Level::WARN), 30);
        assert_eq!(level_of(&Level::TRACE), 10);
    }
}
