//! A recording read back (`replay`, `plot`): one file, several, or a directory of a
//! rotated run; the run's metadata, its tick records and obstacle tables in tick order.
//! A file cut short (a crash, kill -9) is read up to its last complete chunk and says so.

use super::{TableRecord, TickRecord};
use crate::recording::file::{META_END, META_RUN};
use crate::recording::messages::{CHANNELS, OBSTACLES, TICK, decode_table, decode_tick};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {reason}")]
    File { path: String, reason: String },
    #[error("{0}: no servoloop recording (*.mcap) in it")]
    Empty(String),
}

/// What the files held.
#[derive(Debug, Default)]
pub struct Recording {
    /// The first file's `servoloop` metadata (the configuration, the robot, the joints).
    pub meta: BTreeMap<String, String>,
    pub ticks: Vec<TickRecord>,
    pub tables: BTreeMap<u64, TableRecord>,
    pub files: Vec<PathBuf>,
    /// Files that ended early: (file, what the reader met).
    pub cut_short: Vec<(PathBuf, String)>,
    /// Records the recorder lost (the newest count any file carried).
    pub records_dropped: u64,
}

impl Recording {
    /// The joint names the recording stored.
    pub fn joint_names(&self) -> Vec<String> {
        self.meta
            .get("joint_names")
            .and_then(|j| serde_json::from_str(j).ok())
            .unwrap_or_default()
    }
}

/// The `.mcap` files `paths` name: files as given, a directory's recordings sorted by
/// name (that is, by time).
pub fn files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, RecordingError> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let listed = crate::recording::file::recordings(p, "").map_err(|e| RecordingError::File {
                path: p.display().to_string(),
                reason: e.to_string(),
            })?;
            let before = out.len();
            out.extend(listed.into_iter().map(|(f, _)| f));
            if out.len() == before {
                return Err(RecordingError::Empty(p.display().to_string()));
            }
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

/// The largest recording file read: the largest `--record-file-bytes` (1 GiB) and the
/// chunk being written when the file was closed, with room to spare. A larger file, or
/// one that is not a regular file (/dev/zero), is refused before it is read.
pub const MAX_RECORDING_FILE_BYTES: u64 = (1 << 30) + (64 << 20);

/// The largest record (a message, a metadata record, a chunk as stored) and the largest
/// chunk once decompressed: what the recorder writes is a 1 MiB chunk
/// ([`CHUNK_BYTES`](crate::recording::file::CHUNK_BYTES)) closed after the message that
/// filled it (a tick record or an obstacle table, a few KiB), and one metadata record
/// holding the URDF (at most [`MAX_URDF_BYTES`](crate::config::MAX_URDF_BYTES), 4 MiB) and
/// the configuration as JSON (from a file of at most 1 MiB). A length past this, read
/// from a file, is refused before anything of that length is allocated or decompressed.
pub const MAX_RECORD_BYTES: u64 = 8 << 20;

/// Reads every file (in the order given) into one recording, ticks sorted.
pub fn read(paths: &[PathBuf]) -> Result<Recording, RecordingError> {
    let mut rec = Recording::default();
    for path in files(paths)? {
        read_one(&path, &mut rec)?;
        rec.files.push(path);
    }
    rec.ticks.sort_by_key(|r| r.tick);
    rec.ticks.dedup_by_key(|r| r.tick);
    Ok(rec)
}

/// The sans-io reader's options: every record length bounded by [`MAX_RECORD_BYTES`]
/// (mcap's own readers bound it by the file's length, or not at all inside a chunk), the
/// end magic not required (a file cut short is read up to its last complete record).
fn options(emit_chunks: bool) -> mcap::sans_io::LinearReaderOptions {
    mcap::sans_io::LinearReaderOptions::default()
        .with_skip_end_magic(true)
        .with_emit_chunks(emit_chunks)
        .with_record_length_limit(MAX_RECORD_BYTES as usize)
}

/// Reads into `buf` (a sans-io reader's read request) from `file`: 0 at its end.
fn fill(file: &mut impl std::io::Read, buf: &mut [u8]) -> std::io::Result<usize> {
    loop {
        match file.read(buf) {
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            r => return r,
        }
    }
}

/// A length the file declares past what a servoloop recording holds: the file is refused.
/// Not the length `u64::MAX`: that is mcap's writer's placeholder for the chunk it was
/// writing when the file ended (a crash, a full disk), which makes the file one cut short.
fn too_large(e: &mcap::McapError) -> bool {
    match e {
        mcap::McapError::RecordTooLarge { len, .. } | mcap::McapError::ChunkTooLarge(len) => *len != u64::MAX,
        _ => false,
    }
}

fn read_one(path: &Path, rec: &mut Recording) -> Result<(), RecordingError> {
    let shown = path.display().to_string();
    let bad = |reason: String| RecordingError::File {
        path: shown.clone(),
        reason,
    };
    let open = || crate::config::open_bounded(path, MAX_RECORDING_FILE_BYTES, "a servoloop recording");
    let mut file = open().map_err(bad)?;
    let mut magic = [0u8; 8];
    let n = fill(&mut file, &mut magic).map_err(|e| bad(format!("cannot read: {e}")))?;
    if magic[..n] != mcap::MAGIC[..] {
        return Err(bad("not an MCAP file (no magic bytes)".into()));
    }
    let mut file = open().map_err(bad)?;
    let saw_run = read_metadata(&mut file, rec).map_err(bad)?;
    if !saw_run {
        return Err(bad("no servoloop metadata: not a servoloop recording".into()));
    }
    let mut file = open().map_err(bad)?;
    let mut reader = mcap::sans_io::MessageReader::new_with_options(options(false));
    while let Some(event) = reader.next_event() {
        let m = match event {
            Ok(mcap::sans_io::MessageReadEvent::ReadRequest(want)) => {
                let n = fill(&mut file, reader.insert(want)).map_err(|e| bad(format!("cannot read: {e}")))?;
                reader.notify_read(n);
                continue;
            }
            Ok(mcap::sans_io::MessageReadEvent::Message(m)) => m,
            Err(e) if too_large(&e) => return Err(bad(format!("{e}: {}", limit_reason()))),
            Err(e) => {
                rec.cut_short.push((path.to_path_buf(), e.to_string()));
                break;
            }
        };
        let decoded = if m.channel.topic == CHANNELS[TICK].topic {
            decode_tick(&m.data).map(|t| {
                rec.records_dropped = rec.records_dropped.max(t.dropped_before);
                rec.ticks.push(t);
            })
        } else if m.channel.topic == CHANNELS[OBSTACLES].topic {
            decode_table(&m.data).map(|t| {
                rec.tables.insert(t.tick, t);
            })
        } else {
            Ok(())
        };
        decoded.map_err(|e| bad(format!("{} message {}: {e}", m.channel.topic, m.sequence)))?;
    }
    Ok(())
}

fn limit_reason() -> String {
    format!("a servoloop recording's records and chunks hold at most {MAX_RECORD_BYTES} bytes")
}

/// The run's metadata and the recorder's drop count, from the records outside the chunks;
/// every chunk's declared uncompressed size checked against [`MAX_RECORD_BYTES`] before
/// any of it is decompressed. Whether the file holds a servoloop run's metadata.
fn read_metadata(file: &mut impl std::io::Read, rec: &mut Recording) -> Result<bool, String> {
    use mcap::records::{Record, op};
    let mut reader = mcap::sans_io::LinearReader::new_with_options(options(true));
    let mut saw_run = false;
    while let Some(event) = reader.next_event() {
        let (opcode, data) = match event {
            Ok(mcap::sans_io::LinearReadEvent::ReadRequest(want)) => {
                let n = fill(file, reader.insert(want)).map_err(|e| format!("cannot read: {e}"))?;
                reader.notify_read(n);
                continue;
            }
            Ok(mcap::sans_io::LinearReadEvent::Record { opcode, data }) => (opcode, data),
            Err(e) if too_large(&e) => return Err(format!("{e}: {}", limit_reason())),
            Err(_) => break, // cut short: the message pass says where
        };
        if opcode != op::CHUNK && opcode != op::METADATA {
            continue;
        }
        match mcap::parse_record(opcode, data) {
            Ok(Record::Chunk { header, .. }) if header.uncompressed_size > MAX_RECORD_BYTES => {
                return Err(format!(
                    "a chunk declares {} bytes uncompressed: {}",
                    header.uncompressed_size,
                    limit_reason()
                ));
            }
            Ok(Record::Metadata(m)) if m.name == META_RUN => {
                saw_run = true;
                if rec.meta.is_empty() {
                    rec.meta = m.metadata;
                }
            }
            Ok(Record::Metadata(m)) if m.name == META_END => {
                if let Some(d) = m.metadata.get("records_dropped").and_then(|d| d.parse().ok()) {
                    rec.records_dropped = rec.records_dropped.max(d);
                }
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    Ok(saw_run)
}
