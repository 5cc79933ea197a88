//! Reading a bag — a rosbag2 directory or a single `.mcap` file — without trusting it: a file
//! cut short (a killed recorder) or corrupted yields every message before the damage, and the
//! damage is reported by file and position instead of failing the whole read.

use std::collections::{BTreeMap, HashMap};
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
    /// Its MCAP metadata records, by name, in file order.
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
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

/// The longest record read, inside or outside a chunk (the recorder writes chunks of 768 KiB).
/// The mcap crate's `MessageStream` reserves whatever length a chunk's inner record claims, and
/// a damaged length aborted the process (found by fuzz/fuzz_targets/mcap_file.rs); its sans-io
/// reader checks every length against this limit.
pub const MAX_RECORD_BYTES: usize = 64 << 20;

/// Reads the messages of one MCAP file's `bytes` into `messages`, as far as they can be read,
/// and reports what was found (`file` names it in the report).
pub fn read_mcap(bytes: &[u8], file: &Path, messages: &mut Vec<RecordedMessage>) -> FileReport {
    // The mcap crate's reader subtracts an uncompressed chunk's record lengths from the chunk's
    // size without checking (an overflow panic, found by the fuzzer): such a chunk is cut short
    // before the record that does not fit, so the records before it and later chunks are read.
    let (repaired, repair) = cut_overrunning_chunks(bytes);
    let mut report = read_guarded(&repaired, file, messages);
    if let Some(repair) = repair {
        report.problem = Some(match report.problem {
            Some(p) => format!("{repair}; {p}"),
            None => repair,
        });
    }
    report
}

fn read_guarded(bytes: &[u8], file: &Path, messages: &mut Vec<RecordedMessage>) -> FileReport {
    // Any other panic of the parser on damaged bytes becomes a report, not a crash.
    let before = messages.len();
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        read_records(bytes, file, messages)
    })) {
        Ok(report) => report,
        Err(_) => FileReport {
            metadata: Vec::new(),
            path: file.to_path_buf(),
            messages: (messages.len() - before) as u64,
            indexed: false,
            problem: Some(format!(
                "damaged after {} messages: the MCAP parser failed on it",
                messages.len() - before
            )),
        },
    }
}

fn read_records(bytes: &[u8], file: &Path, messages: &mut Vec<RecordedMessage>) -> FileReport {
    use mcap::records::Record;
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

    let mut report = FileReport {
        path: file.to_path_buf(),
        messages: 0,
        indexed: false,
        problem: None,
        metadata: Vec::new(),
    };
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(true)
            .with_record_length_limit(MAX_RECORD_BYTES),
    );
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, (String, u16)> = HashMap::new();
    let mut rest = bytes;
    let damage = |report: &FileReport, what: String| {
        if report.messages == 0 && matches!(bytes.get(..8), Some(m) if m != mcap::MAGIC) {
            "not an MCAP file (bad magic number)".to_string()
        } else {
            format!(
                "damaged after {} messages (file of {} bytes, cut short or corrupt): {what}",
                report.messages,
                bytes.len()
            )
        }
    };
    while let Some(event) = reader.next_event() {
        let record = match event {
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
                continue;
            }
            // Only the records a bag's messages need are parsed: the crate's parser of others
            // (attachments) panics on short bodies (found by the fuzzer).
            Ok(LinearReadEvent::Record { data, opcode }) => match opcode {
                mcap::records::op::SCHEMA
                | mcap::records::op::CHANNEL
                | mcap::records::op::MESSAGE
                | mcap::records::op::METADATA => mcap::parse_record(opcode, data),
                // A footer pointing at a summary section: the file was closed cleanly.
                mcap::records::op::FOOTER => {
                    report.indexed = data.get(..8).is_some_and(|start| start != [0u8; 8]);
                    continue;
                }
                _ => continue,
            },
            Err(e) => Err(e),
        };
        match record {
            Ok(Record::Schema { header, .. }) => {
                schemas.insert(header.id, header.name);
            }
            Ok(Record::Channel(c)) => {
                channels.insert(c.id, (c.topic, c.schema_id));
            }
            Ok(Record::Metadata(m)) => report.metadata.push((m.name, m.metadata)),
            Ok(Record::Message { header, data }) => {
                let Some((topic, schema_id)) = channels.get(&header.channel_id) else {
                    report.problem = Some(damage(
                        &report,
                        format!(
                            "a message on channel {} that was never defined",
                            header.channel_id
                        ),
                    ));
                    break;
                };
                messages.push(RecordedMessage {
                    topic: topic.clone(),
                    type_name: schemas.get(schema_id).cloned().unwrap_or_default(),
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    data: data.into_owned(),
                });
                report.messages += 1;
            }
            Ok(_) => {}
            Err(e) => {
                report.problem = Some(damage(&report, e.to_string()));
                break;
            }
        }
    }
    if !report.indexed && report.problem.is_none() {
        report.problem = Some("no summary: the recorder did not close the file (messages up to its last flush are kept)".into());
    }
    report
}

/// `bytes` with every top-level Chunk record's records length cut to what fits: the chunk's own
/// length, and for an uncompressed chunk, the records before the first one that runs past the
/// chunk's end (or the file's). Also what was cut, for the report. The scan stops at the footer
/// or at the end of the file.
fn cut_overrunning_chunks(bytes: &[u8]) -> (std::borrow::Cow<'_, [u8]>, Option<String>) {
    const CHUNK: u8 = 0x06;
    const FOOTER: u8 = 0x02;
    let u64_at = |b: &[u8], at: usize| -> Option<u64> {
        Some(u64::from_le_bytes(b.get(at..at.checked_add(8)?)?.try_into().ok()?))
    };
    let mut out = std::borrow::Cow::Borrowed(bytes);
    let mut first_cut = None;
    let mut at = mcap::MAGIC.len();
    while let (Some(&opcode), Some(len)) = (bytes.get(at), u64_at(bytes, at + 1)) {
        let body = at + 9;
        if opcode == FOOTER {
            break;
        }
        // A record cut short by the end of the file is read as far as it goes.
        let end = usize::try_from(len)
            .ok()
            .and_then(|l| body.checked_add(l))
            .map_or(bytes.len(), |e| e.min(bytes.len()));
        // Chunk body: start time, end time, uncompressed size, uncompressed CRC, compression
        // (u32 length + text), records (u64 length + bytes).
        let compression_len = bytes
            .get(body + 28..body + 32)
            .map(|b| u32::from_le_bytes(b.try_into().unwrap_or_default()) as usize);
        if let (CHUNK, Some(compression_len)) = (opcode, compression_len) {
            let records_len_at = body + 32 + compression_len;
            let records_at = records_len_at + 8;
            let Some(records_len) = u64_at(bytes, records_len_at) else { break };
            let mut fits = end.saturating_sub(records_at);
            let mut why = None;
            if records_len > fits as u64 {
                why =
                    Some(format!("the chunk at byte {at} holds fewer record bytes than it claims"));
            } else {
                fits = records_len as usize;
            }
            if compression_len == 0 {
                let mut inner = records_at;
                while inner < records_at + fits {
                    match u64_at(bytes, inner + 1)
                        .and_then(|l| usize::try_from(l).ok())
                        .and_then(|l| (inner + 9).checked_add(l))
                        .filter(|&e| e <= records_at + fits)
                    {
                        Some(e) => inner = e,
                        None => {
                            why = Some(format!(
                                "the chunk at byte {at} has a record at byte {inner} that runs \
                                 past its end (the records before it are read)"
                            ));
                            fits = inner - records_at;
                        }
                    }
                }
            }
            if let Some(why) = why {
                out.to_mut()[records_len_at..records_at]
                    .copy_from_slice(&(fits as u64).to_le_bytes());
                first_cut.get_or_insert(why);
            }
        }
        if end == bytes.len() {
            break;
        }
        at = end;
    }
    (out, first_cut)
}
