//! The named QoS profiles of every fmrl topic, in one place; no topic relies on a library
//! default (ros2-client's default subscription is best-effort, keep-last 1).
//!
//! Resource limits: ros2-client 0.12's `QosProfile` has no ResourceLimits field, and RustDDS
//! bounds a reader's cache at 64 samples when none are given; a reader that falls further
//! behind loses samples even under RELIABLE (measured on this kind of machine under CPU load).
//! RustDDS raises that bound to the KeepLast depth when the depth is larger
//! (`TopicCache::update_keep_limits`), so the loss-sensitive profile uses
//! `KeepLast { depth: LOSSLESS_DEPTH }`: the explicit limit is the depth. Writers retain up to
//! 8192 unacknowledged samples (RustDDS's `DEFAULT_WRITER_MAX_SAMPLES`).
//!
//! RustDDS acknowledges a sample when it reaches the reader's cache, not when the application
//! takes it, and evicts the oldest untaken samples beyond the bound: a reader that falls
//! LOSSLESS_DEPTH samples behind loses data under RELIABLE. With a bound of 10,000, four
//! publishers bursting 20,000 trajectories each at a recorder competing with two busy processes
//! lost 2,660 and 6,754 of 80,000 in two runs (tests/tests/load.rs: 0 lost at 100,000). The
//! bound is therefore 100,000 samples, which a reader reaches only by stalling for seconds at
//! the pipeline's rate. The cost is memory: RustDDS keeps up to that many recent samples per
//! topic on both sides (measured: a recorder that had received the 80,000 held 62 MB resident,
//! each publisher of 20,000 24 MB).

use std::time::Duration;

use ros2_client::qos::{Durability, History, QosProfile, Reliability, WhenFull};

/// Samples a loss-sensitive reader may hold before the application takes them.
pub const LOSSLESS_DEPTH: usize = 100_000;
// The depth must exceed RustDDS's default reader-cache bound (64) to matter.
const _: () = assert!(LOSSLESS_DEPTH > 64);

/// How long a reliable publish waits for window space before reporting failure.
pub const PUBLISH_BLOCKING: Duration = Duration::from_secs(2);

/// Data that must not be lost: trajectories, failures, expert labels, dataset edits,
/// counterexamples, verification reports. RELIABLE, TRANSIENT_LOCAL, KEEP_LAST(100,000).
/// TRANSIENT_LOCAL because a node killed and restarted must get what was published while it
/// was down: the writers keep their last 100,000 samples anyway (for RELIABLE), and a
/// restarted reader receives them; a restarted learner drops those its checkpoint already
/// holds by their sequence numbers.
pub const LOSSLESS: QosProfile = QosProfile::publisher_default()
    .reliability(Reliability::Reliable { when_full: WhenFull::Wait(PUBLISH_BLOCKING) })
    .durability(Durability::TransientLocal)
    .history(History::KeepLast { depth: LOSSLESS_DEPTH });

/// The simulator/actor loop (state and action batches): RELIABLE so a batch step is never
/// skipped, VOLATILE, KEEP_LAST(64) (the loop has at most one batch in flight per direction).
pub const CONTROL_LOOP: QosProfile = QosProfile::publisher_default()
    .reliability(Reliability::Reliable { when_full: WhenFull::Wait(PUBLISH_BLOCKING) })
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 64 });

/// Policy weights and pipeline status: the latest value, delivered to late joiners.
/// RELIABLE, TRANSIENT_LOCAL, KEEP_LAST(1).
pub const LATEST: QosProfile = QosProfile::publisher_default()
    .reliability(Reliability::Reliable { when_full: WhenFull::Wait(PUBLISH_BLOCKING) })
    .durability(Durability::TransientLocal)
    .history(History::KeepLast { depth: 1 });

/// The live view for RViz and Foxglove: RELIABLE, VOLATILE, KEEP_LAST(1). A reliable writer
/// matches reliable readers (RViz's displays subscribe so by default) and best-effort ones
/// (Foxglove); a frame that finds the send window full is dropped at once (`WhenFull::Fail`)
/// and replaced by the next, so a slow viewer never holds up the game.
pub const VIEW: QosProfile = QosProfile::subscription_default()
    .reliability(Reliability::Reliable { when_full: WhenFull::Fail })
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 1 });

/// A node's reader of `/clock` under `use_sim_time`, as rclcpp's clock subscription:
/// BEST_EFFORT (it matches reliable and best-effort clocks), VOLATILE, KEEP_LAST(1).
pub const CLOCK: QosProfile = QosProfile::subscription_default()
    .reliability(Reliability::BestEffort)
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 1 });

/// Service requests and replies (the parameter services, the Trigger services), as rmw's
/// services default: RELIABLE, VOLATILE, KEEP_LAST(10).
pub const SERVICES: QosProfile = QosProfile::publisher_default()
    .reliability(Reliability::Reliable { when_full: WhenFull::Wait(PUBLISH_BLOCKING) })
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 10 });

/// Every named profile with its name.
pub const PROFILES: [(&str, QosProfile); 6] = [
    ("LOSSLESS", LOSSLESS),
    ("CONTROL_LOOP", CONTROL_LOOP),
    ("LATEST", LATEST),
    ("VIEW", VIEW),
    ("CLOCK", CLOCK),
    ("SERVICES", SERVICES),
];

/// The name of `profile` if it is one of the named profiles.
pub fn profile_name(profile: &QosProfile) -> Option<&'static str> {
    PROFILES.iter().find(|(_, p)| p == profile).map(|(name, _)| *name)
}

#[cfg(test)]
mod tests {
    use rustdds::policy;
    use rustdds::QosPolicies;

    use super::*;

    #[test]
    fn profiles_reach_rustdds_as_named() {
        let lossless = QosPolicies::from(&LOSSLESS);
        assert!(matches!(lossless.reliability(), Some(policy::Reliability::Reliable { .. })));
        assert_eq!(
            lossless.history(),
            Some(policy::History::KeepLast { depth: LOSSLESS_DEPTH as i32 })
        );
        assert_eq!(lossless.durability(), Some(policy::Durability::TransientLocal));
        let latest = QosPolicies::from(&LATEST);
        assert_eq!(latest.durability(), Some(policy::Durability::TransientLocal));
        assert_eq!(latest.history(), Some(policy::History::KeepLast { depth: 1 }));
        assert!(matches!(
            QosPolicies::from(&VIEW).reliability(),
            Some(policy::Reliability::Reliable { .. })
        ));
    }

    #[test]
    fn each_profile_is_told_apart_by_its_name() {
        for (name, profile) in &PROFILES {
            assert_eq!(profile_name(profile), Some(*name));
        }
        assert_eq!(profile_name(&QosProfile::publisher_default()), None);
    }
}
