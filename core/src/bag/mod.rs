//! Bags: recording the pipeline's messages to MCAP in ROS 2's rosbag2 layout, and reading them
//! back. The message bytes are CDR as on the wire; this module knows nothing of the types
//! beyond their names and schema texts (the node crates encode and decode).
//!
//! * [`writer`]: rosbag2 directories of split, zstd-chunked MCAP files with `metadata.yaml`.
//! * [`reader`]: every readable message of a bag, damage reported per file.
//! * [`qos`]: the `offered_qos_profiles` YAML rosbag2 records.
//!
//! A bag of the pipeline also names the game its episodes were played in, in an MCAP metadata
//! record ([`GAME_RECORD`]), so that re-simulating it judges them by that game's rules.

pub mod qos;
pub mod reader;
pub mod writer;

pub use qos::RecordedQos;
pub use reader::{read_bag, read_mcap, BagRead, FileReport, RecordedMessage};
pub use writer::{BagWriter, TopicSpec, WriterOptions};

use std::collections::BTreeMap;

use crate::pong::PongConfig;

/// The MCAP metadata record that holds the game a bag's episodes were played in.
pub const GAME_RECORD: &str = "fmrl_game";
/// Its one key: the game's configuration as JSON.
pub const GAME_KEY: &str = "pong_config";

/// The pairs of the [`GAME_RECORD`] of a bag recorded in `game`.
pub fn game_record(game: &PongConfig) -> BTreeMap<String, String> {
    let json = serde_json::to_string(game).expect("a game configuration serialises");
    BTreeMap::from([(GAME_KEY.to_string(), json)])
}

impl BagRead {
    /// The game the bag's files record (every file that records one must record the same),
    /// or `None` if none does.
    pub fn game(&self) -> Result<Option<PongConfig>, BagError> {
        let mut found: Option<(PongConfig, &std::path::Path)> = None;
        for file in &self.files {
            for (name, pairs) in &file.metadata {
                if name != GAME_RECORD {
                    continue;
                }
                let where_ = file.path.display();
                let bad = |what: String| {
                    BagError::BadMetadata(format!("{where_}: its {GAME_RECORD} record {what}"))
                };
                let json = pairs.get(GAME_KEY).ok_or_else(|| bad(format!("has no {GAME_KEY}")))?;
                let game: PongConfig =
                    serde_json::from_str(json).map_err(|e| bad(format!("is not a game: {e}")))?;
                game.validate().map_err(|e| bad(format!("is an invalid game: {e}")))?;
                match &found {
                    Some((first, at)) if *first != game => {
                        return Err(BagError::BadMetadata(format!(
                            "{} and {where_} record different games",
                            at.display()
                        )));
                    }
                    Some(_) => {}
                    None => found = Some((game, &file.path)),
                }
            }
        }
        Ok(found.map(|(game, _)| game))
    }
}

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
    /// A metadata record of the bag cannot be used.
    #[error("{0}")]
    BadMetadata(String),
}

impl BagError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> BagError {
        BagError::Io { path: path.display().to_string(), source }
    }
}

#[cfg(test)]
mod tests;
