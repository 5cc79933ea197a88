//! Taking a sample with an optional busy-wait first. RustDDS hands a sample to a waiting task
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
