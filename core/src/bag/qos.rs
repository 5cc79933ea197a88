//! The QoS a topic was offered with, written the way rosbag2 writes it: a YAML string of a
//! profile list in each MCAP channel's `offered_qos_profiles` and a YAML list in
//! `metadata.yaml` (version 9: string enums; durations of 2^63-1 ns mean "infinite").

use serde::{Deserialize, Serialize};

/// The parts of a QoS profile rosbag2 records.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RecordedQos {
    /// KEEP_LAST depth (`None`: KEEP_ALL).
    pub depth: Option<usize>,
    /// RELIABLE (else BEST_EFFORT).
    pub reliable: bool,
    /// TRANSIENT_LOCAL (else VOLATILE).
    pub transient_local: bool,
}

impl RecordedQos {
    /// The profile as rosbag2's YAML list entry, indented by `indent` spaces.
    pub fn yaml_entry(&self, indent: usize) -> String {
        let pad = " ".repeat(indent);
        let infinite = |key: &str| {
            format!("{pad}  {key}:\n{pad}    sec: 9223372036\n{pad}    nsec: 854775807\n")
        };
        let (history, depth) = match self.depth {
            Some(d) => ("keep_last", d),
            None => ("keep_all", 0),
        };
        let mut s = format!("{pad}- history: {history}\n{pad}  depth: {depth}\n");
        s.push_str(&format!(
            "{pad}  reliability: {}\n",
            if self.reliable { "reliable" } else { "best_effort" }
        ));
        s.push_str(&format!(
            "{pad}  durability: {}\n",
            if self.transient_local { "transient_local" } else { "volatile" }
        ));
        s.push_str(&infinite("deadline"));
        s.push_str(&infinite("lifespan"));
        s.push_str(&format!("{pad}  liveliness: automatic\n"));
        s.push_str(&infinite("liveliness_lease_duration"));
        s.push_str(&format!("{pad}  avoid_ros_namespace_conventions: false\n"));
        s
    }

    /// The channel metadata value: the one-profile list as a YAML string (no final newline).
    pub fn channel_metadata(&self) -> String {
        self.yaml_entry(0).trim_end().to_string()
    }
}
