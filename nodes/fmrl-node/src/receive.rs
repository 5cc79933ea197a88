//! Reading the nodes' input streams: an unreadable sample is logged and skipped, the same way
//! in every node ([`input`]). And taking a sample with an optional busy-wait first. RustDDS hands a sample to a waiting task
//! through a notification and a thread wake-up, each tens of microseconds on a loaded 2-core
//! VM; a loop that polls `take` for a bounded time picks the sample up as soon as the DDS
//! thread has stored it. The spin costs a core while it lasts, so it is opt-in.

use std::time::{Duration, Instant};

use ros2_client::{MessageInfo, ReadResult, Subscription};
use serde::de::DeserializeOwned;

/// The next sample of `subscription`: polled for up to `spin`, then awaited until `deadline`
/// (`None` when the deadline passed first).
pub async fn take_within<M: DeserializeOwned + 'static>(
    subscription: &Subscription<M>,
    spin: Duration,
    deadline: tokio::time::Instant,
) -> Option<ReadResult<(M, MessageInfo)>> {
    if !spin.is_zero() {
        let until = Instant::now() + spin;
        loop {
            match subscription.take() {
                Ok(Some(sample)) => return Some(Ok(sample)),
                Err(e) => return Some(Err(e)),
                Ok(None) if Instant::now() >= until => break,
                Ok(None) => std::hint::spin_loop(),
            }
        }
    }
    tokio::time::timeout_at(deadline, subscription.async_take()).await.ok()
}

/// What a node does with what its input streams give: skip an unreadable sample, or stop when
/// a stream ends.
pub trait Inputs {
    /// An unreadable sample was logged and is skipped.
    fn skipped() -> Self;
    /// The stream ended.
    fn closed() -> Self;
}

/// `take(m)` for a message read from a stream, [`Inputs::skipped`] with a log line naming
/// `what` for an unreadable one, [`Inputs::closed`] when the stream ended.
pub fn input<M, E: std::fmt::Display, I: Inputs>(
    m: Option<Result<M, E>>,
    what: &str,
    take: impl FnOnce(M) -> I,
) -> I {
    match m {
        Some(Ok(m)) => take(m),
        Some(Err(e)) => {
            tracing::warn!(error = %e, "unreadable {what}");
            I::skipped()
        }
        None => I::closed(),
    }
}
