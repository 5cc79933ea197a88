//! Writing a rosbag2 bag: a directory holding `<name>_0.mcap`, `<name>_1.mcap`, ... in the ros2
//! profile (`cdr` messages, `ros2msg` schemas, `offered_qos_profiles` per channel, zstd chunks,
//! message and chunk indexes, summary) and the `metadata.yaml` that `ros2 bag info` and
//! `ros2 bag play` read. Files split by size or duration. Every `flush_interval` the open chunk
//! is closed and written, which bounds what a crash can lose; a clean finish indexes the file.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Duration;

use mcap::records::MessageHeader;

use super::qos::RecordedQos;
use super::BagError;

/// zstd level of the chunks: the fastest. At the pipeline's full rate, level 3 (zstd's
/// default) was the recorder's largest single cost in a profile (2026-12-15).
pub const ZSTD_LEVEL: u32 = 1;

/// How a bag is written.
#[derive(Clone, Debug, PartialEq)]
pub struct WriterOptions {
    /// Start a new file after this many message bytes (0: never).
    pub split_bytes: u64,
    /// Start a new file after this much recorded time (None: never).
    pub split_duration: Option<Duration>,
    /// Longest time between flushes (what a crash may lose).
    pub flush_interval: Duration,
    /// zstd chunks (else uncompressed, rosbag2's default).
    pub zstd: bool,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            split_bytes: 256 << 20,
            split_duration: None,
            flush_interval: Duration::from_secs(1),
            zstd: true,
        }
    }
}

/// A topic of the bag.
#[derive(Clone, Debug, PartialEq)]
pub struct TopicSpec {
    /// Full topic name, e.g. `/fmrl/trajectories`.
    pub name: String,
    /// ROS type, e.g. `pong_msgs/msg/Trajectory`.
    pub type_name: String,
    /// `ros2msg` schema text with dependencies inlined.
    pub schema: String,
    /// The QoS it was offered with.
    pub qos: RecordedQos,
}

struct FileStats {
    path: String,
    first: Option<u64>,
    last: u64,
    messages: u64,
}

/// A bag being written.
pub struct BagWriter {
    dir: PathBuf,
    name: String,
    options: WriterOptions,
    topics: Vec<TopicSpec>,
    counts: Vec<u64>,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    channels: Vec<Option<u16>>,
    files: Vec<FileStats>,
    bytes_in_file: u64,
    last_flush: u64,
    sequence: u32,
    /// Metadata records, written at the start of every file.
    metadata: Vec<mcap::records::Metadata>,
}

fn mcap_err(e: mcap::McapError) -> BagError {
    BagError::Mcap(e.to_string())
}

impl BagWriter {
    /// Creates the bag directory `dir` (which must not exist yet).
    pub fn create(dir: &Path, options: WriterOptions) -> Result<BagWriter, BagError> {
        if dir.exists() {
            return Err(BagError::Exists(dir.display().to_string()));
        }
        std::fs::create_dir_all(dir).map_err(|e| BagError::io(dir, e))?;
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .filter(|n| !n.is_empty())
            .unwrap_or_else(|| "bag".into());
        Ok(BagWriter {
            dir: dir.to_path_buf(),
            name,
            options,
            topics: Vec::new(),
            counts: Vec::new(),
            writer: None,
            channels: Vec::new(),
            files: Vec::new(),
            bytes_in_file: 0,
            last_flush: 0,
            sequence: 0,
            metadata: Vec::new(),
        })
    }

    /// Declares a topic; returns its id for [`BagWriter::write`].
    pub fn add_topic(&mut self, topic: TopicSpec) -> usize {
        self.topics.push(topic);
        self.counts.push(0);
        self.channels.push(None);
        self.topics.len() - 1
    }

    /// Adds an MCAP metadata record, written into every file of the bag (a reader of one file
    /// of a split bag finds it too).
    pub fn add_metadata(
        &mut self,
        name: &str,
        pairs: BTreeMap<String, String>,
    ) -> Result<(), BagError> {
        let record = mcap::records::Metadata { name: name.into(), metadata: pairs };
        if let Some(w) = self.writer.as_mut() {
            w.write_metadata(&record).map_err(mcap_err)?;
        }
        self.metadata.push(record);
        Ok(())
    }

    fn open_file(&mut self) -> Result<(), BagError> {
        let file_name = format!("{}_{}.mcap", self.name, self.files.len());
        let path = self.dir.join(&file_name);
        let file = File::create(&path).map_err(|e| BagError::io(&path, e))?;
        let compression = self.options.zstd.then_some(mcap::Compression::Zstd);
        let mut writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("fmrl ", env!("CARGO_PKG_VERSION")))
            .compression(compression)
            .compression_level(ZSTD_LEVEL)
            .chunk_size(Some(768 * 1024))
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        for record in &self.metadata {
            writer.write_metadata(record).map_err(mcap_err)?;
        }
        self.writer = Some(writer);
        self.channels.iter_mut().for_each(|c| *c = None);
        self.files.push(FileStats { path: file_name, first: None, last: 0, messages: 0 });
        self.bytes_in_file = 0;
        Ok(())
    }

    fn close_file(&mut self) -> Result<(), BagError> {
        if let Some(mut w) = self.writer.take() {
            w.finish().map_err(mcap_err)?;
        }
        Ok(())
    }

    /// Writes one CDR message (with its 4-byte encapsulation header) of `topic` received at
    /// `log_time` and sent at `publish_time` (nanoseconds since the epoch).
    pub fn write(
        &mut self,
        topic: usize,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), BagError> {
        let spec = self.topics.get(topic).ok_or(BagError::UnknownTopic(topic))?.clone();
        let split_size =
            self.options.split_bytes > 0 && self.bytes_in_file >= self.options.split_bytes;
        let split_time =
            match (self.options.split_duration, self.files.last().and_then(|f| f.first)) {
                (Some(d), Some(first)) => log_time.saturating_sub(first) >= d.as_nanos() as u64,
                _ => false,
            };
        if self.writer.is_none() || split_size || split_time {
            self.close_file()?;
            self.open_file()?;
            self.last_flush = log_time;
        }
        let writer = self.writer.as_mut().ok_or(BagError::Closed)?;
        let channel = match self.channels[topic] {
            Some(c) => c,
            None => {
                let schema = writer
                    .add_schema(&spec.type_name, "ros2msg", spec.schema.as_bytes())
                    .map_err(mcap_err)?;
                let mut metadata = BTreeMap::new();
                metadata.insert("offered_qos_profiles".to_string(), spec.qos.channel_metadata());
                metadata.insert("topic_type_hash".to_string(), String::new());
                let c =
                    writer.add_channel(schema, &spec.name, "cdr", &metadata).map_err(mcap_err)?;
                self.channels[topic] = Some(c);
                c
            }
        };
        let header =
            MessageHeader { channel_id: channel, sequence: self.sequence, log_time, publish_time };
        writer.write_to_known_channel(&header, data).map_err(mcap_err)?;
        self.sequence = self.sequence.wrapping_add(1);
        self.bytes_in_file += data.len() as u64;
        self.counts[topic] += 1;
        if let Some(f) = self.files.last_mut() {
            f.first.get_or_insert(log_time);
            f.last = f.last.max(log_time);
            f.messages += 1;
        }
        if log_time.saturating_sub(self.last_flush) >= self.options.flush_interval.as_nanos() as u64
        {
            self.flush(log_time)?;
        }
        Ok(())
    }

    /// Closes the open chunk and writes it out (`now`: nanoseconds since the epoch).
    pub fn flush(&mut self, now: u64) -> Result<(), BagError> {
        if let Some(w) = self.writer.as_mut() {
            w.flush().map_err(mcap_err)?;
        }
        self.last_flush = now;
        Ok(())
    }

    /// Messages written per topic so far.
    pub fn counts(&self) -> impl Iterator<Item = (&TopicSpec, u64)> {
        self.topics.iter().zip(self.counts.iter().copied())
    }

    /// Finishes the last file (summary and indexes) and writes `metadata.yaml`.
    pub fn finish(mut self) -> Result<PathBuf, BagError> {
        self.close_file()?;
        let yaml = self.metadata_yaml();
        let path = self.dir.join("metadata.yaml");
        crate::files::write_atomically(&path, yaml.as_bytes())
            .map_err(|e| BagError::io(&path, e))?;
        Ok(self.dir.clone())
    }

    /// rosbag2's `metadata.yaml`, version 9.
    pub fn metadata_yaml(&self) -> String {
        let first = self.files.iter().filter_map(|f| f.first).min().unwrap_or(0);
        let last = self.files.iter().map(|f| f.last).max().unwrap_or(first);
        let total: u64 = self.counts.iter().sum();
        let mut y = String::from(
            "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n",
        );
        y.push_str(&format!("  duration:\n    nanoseconds: {}\n", last.saturating_sub(first)));
        y.push_str(&format!("  starting_time:\n    nanoseconds_since_epoch: {first}\n"));
        y.push_str(&format!("  message_count: {total}\n  topics_with_message_count:\n"));
        for (t, n) in self.counts() {
            y.push_str(&format!(
                "    - topic_metadata:\n        name: {}\n        type: {}\n        serialization_format: cdr\n        offered_qos_profiles:\n{}        type_description_hash: \"\"\n      message_count: {n}\n",
                t.name,
                t.type_name,
                t.qos.yaml_entry(10)
            ));
        }
        y.push_str(
            "  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n",
        );
        for f in &self.files {
            y.push_str(&format!("    - {}\n", f.path));
        }
        y.push_str("  files:\n");
        for f in &self.files {
            let start = f.first.unwrap_or(first);
            y.push_str(&format!(
                "    - path: {}\n      starting_time:\n        nanoseconds_since_epoch: {start}\n      duration:\n        nanoseconds: {}\n      message_count: {}\n",
                f.path,
                f.last.saturating_sub(start),
                f.messages
            ));
        }
        y.push_str("  custom_data: ~\n  ros_distro: kilted\n");
        y
    }
}
