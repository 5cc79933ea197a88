//! Reading a bag — a rosbag2 directory or a single `.mcap` file — without trusting it: a file
//! cut short (a killed recorder) or corrupted yields every message before the damage, and the
//! damage is reported by file and position instead of failing the whole read.

use std::path::{Path, PathBuf};

use super::BagError;

/// One recorded message.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedMessage {
    /// Topic name.
    pub topic: String,
    /// ROS type of the topic (from its schema).
    pub type_name: String,
    /// Receive time, nanoseconds since the epoch.
    pub log_time: u64,
    /// Send time, nanoseconds since the epoch.
    pub publish_time: u64,
    /// CDR bytes with their encapsulation header.
    pub data: Vec<u8>,
}

/// What reading one file found.
#[derive(Clone, Debug, PartialEq)]
pub struct FileReport {
    /// The file.
    pub path: PathBuf,
    /// Messages read from it.
    pub messages: u64,
    /// Whether it ends with a summary and footer (closed cleanly).
    pub indexed: bool,
    /// The damage found, if any, after the messages read.
    pub problem: Option<String>,
}

/// A read bag.
#[derive(Clone, Debug, Default)]
pub struct BagRead {
    /// Messages in file order.
    pub messages: Vec<RecordedMessage>,
    /// Per file.
    pub files: Vec<FileReport>,
}

/// The `.mcap` files of a bag: `path` itself, or those in the directory `path` in split order.
pub fn bag_files(path: &Path) -> Result<Vec<PathBuf>, BagError> {
    if path.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    if !path.is_dir() {
        return Err(BagError::NotABag(format!(
            "{} is neither a bag directory nor an .mcap file",
            path.display()
        )));
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| BagError::io(path, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    // `<name>_<n>.mcap`: numeric order, so _10 follows _9.
    files.sort_by_key(|p| {
        let stem = p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let n = stem.rsplit('_').next().and_then(|n| n.parse::<u64>().ok()).unwrap_or(u64::MAX);
        (n, stem)
    });
    if files.is_empty() {
        return Err(BagError::NotABag(format!("{} holds no .mcap file", path.display())));
    }
    Ok(files)
}

/// Reads every message of the bag at `path` that can be read.
pub fn read_bag(path: &Path) -> Result<BagRead, BagError> {
    let mut out = BagRead::default();
    for file in bag_files(path)? {
        let bytes = std::fs::read(&file).map_err(|e| BagError::io(&file, e))?;
        let report = read_mcap(&bytes, &file, &mut out.messages);
        out.files.push(report);
    }
    Ok(out)
}

/// Reads the messages of one MCAP file's `bytes` into `messages`, as far as they can be read,
/// and reports what was found (`file` names it in the report).
pub fn read_mcap(bytes: &[u8], file: &Path, messages: &mut Vec<RecordedMessage>) -> FileReport {
    let indexed = matches!(mcap::Summary::read(bytes), Ok(Some(_)));
    let mut report = FileReport { path: file.to_path_buf(), messages: 0, indexed, problem: None };
    match mcap::MessageStream::new_with_options(bytes, mcap::read::Options::IgnoreEndMagic.into()) {
        Err(e) => report.problem = Some(format!("not an MCAP file: {e}")),
        Ok(stream) => {
            for m in stream {
                match m {
                    Ok(m) => {
                        let type_name =
                            m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
                        messages.push(RecordedMessage {
                            topic: m.channel.topic.clone(),
                            type_name,
                            log_time: m.log_time,
                            publish_time: m.publish_time,
                            data: m.data.into_owned(),
                        });
                        report.messages += 1;
                    }
                    Err(mcap::McapError::BadMagic) if report.messages == 0 => {
                        report.problem = Some("not an MCAP file (bad magic number)".into());
                        break;
                    }
                    Err(e) => {
                        report.problem = Some(format!(
                            "damaged after {} messages (file of {} bytes, cut short or corrupt): {e}",
                            report.messages,
                            bytes.len()
                        ));
                        break;
                    }
                }
            }
        }
    }
    if !indexed && report.problem.is_none() {
        report.problem = Some("no summary: the recorder did not close the file (messages up to its last flush are kept)".into());
    }
    report
}
