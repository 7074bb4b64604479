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
/// one that is not a regular file (/dev/zero), is refused before it is read whole.
pub const MAX_RECORDING_FILE_BYTES: u64 = (1 << 30) + (64 << 20);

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

fn read_one(path: &Path, rec: &mut Recording) -> Result<(), RecordingError> {
    let shown = path.display().to_string();
    let bad = |reason: String| RecordingError::File {
        path: shown.clone(),
        reason,
    };
    let data = crate::config::read_bytes_bounded(path, MAX_RECORDING_FILE_BYTES, "a servoloop recording")
        .map_err(bad)?;
    if !data.starts_with(mcap::MAGIC) {
        return Err(bad("not an MCAP file (no magic bytes)".into()));
    }
    let mut saw_run = false;
    let options = enumset::EnumSet::only(mcap::read::Options::IgnoreEndMagic);
    let reader =
        mcap::read::LinearReader::new_with_options(&data, options).map_err(|e| bad(e.to_string()))?;
    for record in reader {
        let Ok(record) = record else { break };
        if let mcap::records::Record::Metadata(m) = record {
            if m.name == META_RUN {
                saw_run = true;
                if rec.meta.is_empty() {
                    rec.meta = m.metadata;
                }
            } else if m.name == META_END
                && let Some(d) = m.metadata.get("records_dropped").and_then(|d| d.parse().ok())
            {
                rec.records_dropped = rec.records_dropped.max(d);
            }
        }
    }
    if !saw_run {
        return Err(bad("no servoloop metadata: not a servoloop recording".into()));
    }
    let stream = mcap::MessageStream::new_with_options(&data, options).map_err(|e| bad(e.to_string()))?;
    for message in stream {
        let m = match message {
            Ok(m) => m,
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
