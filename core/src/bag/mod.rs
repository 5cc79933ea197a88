//! Bags: recording the pipeline's messages to MCAP in ROS 2's rosbag2 layout, and reading them
//! back. The message bytes are CDR as on the wire; this module knows nothing of the types
//! beyond their names and schema texts (the node crates encode and decode).
//!
//! * [`writer`]: rosbag2 directories of split, zstd-chunked MCAP files with `metadata.yaml`.
//! * [`reader`]: every readable message of a bag, damage reported per file.
//! * [`qos`]: the `offered_qos_profiles` YAML rosbag2 records.

pub mod qos;
pub mod reader;
pub mod writer;

pub use qos::RecordedQos;
pub use reader::{read_bag, read_mcap, BagRead, FileReport, RecordedMessage};
pub use writer::{BagWriter, TopicSpec, WriterOptions};

/// Why a bag could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// A file operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        source: std::io::Error,
    },
    /// The MCAP library refused.
    #[error("MCAP: {0}")]
    Mcap(String),
    /// The bag directory exists already.
    #[error("{0} exists already: choose a new bag directory")]
    Exists(String),
    /// Not a bag.
    #[error("{0}")]
    NotABag(String),
    /// A topic id that was never added.
    #[error("topic {0} was never added to the bag")]
    UnknownTopic(usize),
    /// The writer was finished.
    #[error("the bag is closed")]
    Closed,
}

impl BagError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> BagError {
        BagError::Io { path: path.display().to_string(), source }
    }
}

#[cfg(test)]
mod tests;
