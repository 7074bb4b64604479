//! MCAP files (the `mcap` crate, Foxglove's reference implementation): the `ros2`
//! profile, every channel CDR with a `ros2msg` schema ([`messages`]), zstd-compressed
//! chunks of about 1 MiB, the run's metadata (the configuration `replay` rebuilds) at the
//! start and its final counts at the end.
//!
//! A chunk is written whole when it is full, so a file cut short (a crash, kill -9) is
//! readable up to its last complete chunk: at most about 1 MiB of messages (0.1 s at
//! 10 kHz) is lost with it. Files are written in place, never renamed, for that reason.
//!
//! [`Rotation`] is the disk bound: a file is closed at `file_max_bytes`, and the oldest
//! recordings in the directory are removed while the directory's recordings and the file
//! being written could exceed `total_max_bytes`.

use super::messages::{CHANNELS, Encoder};
use super::{TableRecord, TickRecord};
use std::cell::Cell;
use std::collections::BTreeMap;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::rc::Rc;

/// Uncompressed bytes per chunk: what a kill -9 can lose at most.
pub const CHUNK_BYTES: u64 = 1 << 20;
/// The metadata records' names.
pub const META_RUN: &str = "servoloop";
pub const META_END: &str = "servoloop.end";

/// A file that knows its length (the rotation checks it after every tick), shared with
/// the [`McapFile`] that owns the writer around it.
struct Counted {
    file: Box<dyn Sink>,
    pos: u64,
    len: Rc<Cell<u64>>,
}

impl Write for Counted {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(buf)?;
        self.pos += n as u64;
        self.len.set(self.len.get().max(self.pos));
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl Seek for Counted {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        self.pos = self.file.seek(to)?;
        Ok(self.pos)
    }
}

/// What a recording is written into: a file, or memory (to time a write beforehand).
trait Sink: Write + Seek {}
impl<T: Write + Seek> Sink for T {}

/// Why a recording file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: {source}")]
    Mcap { path: String, source: mcap::McapError },
}

/// One open MCAP file with every channel registered.
pub struct McapFile {
    writer: mcap::Writer<BufWriter<Counted>>,
    /// Bytes in the file (what reached it through the buffer).
    len: Rc<Cell<u64>>,
    /// Bytes of the header, the schemas, the channels and the run's metadata: a file no
    /// longer than this plus a chunk may hold no tick.
    header_bytes: u64,
    path: PathBuf,
    channel_ids: [u16; CHANNELS.len()],
    sequence: u32,
    /// Tick records written, and the first and last tick.
    pub ticks: u64,
    pub first_tick: Option<u64>,
    pub last_tick: u64,
}

impl McapFile {
    /// Creates `path` (a new file: an existing one is an error, never overwritten) and
    /// writes the header, the schemas, the channels and the run's metadata.
    pub fn create(path: &Path, meta: &BTreeMap<String, String>) -> Result<Self, RecordError> {
        let shown = path.display().to_string();
        let io = |source| RecordError::Io {
            path: shown.clone(),
            source,
        };
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(io)?;
        Self::over(Box::new(file), path, meta).inspect_err(|_| {
            let _ = std::fs::remove_file(path);
        })
    }

    /// A recording in memory, thrown away: what writing `n` records costs on this machine,
    /// measured before a write that has a deadline.
    pub fn in_memory(meta: &BTreeMap<String, String>) -> Result<Self, RecordError> {
        let sink = std::io::Cursor::new(Vec::with_capacity(4 * CHUNK_BYTES as usize));
        Self::over(Box::new(sink), Path::new("(memory)"), meta)
    }

    fn over(file: Box<dyn Sink>, path: &Path, meta: &BTreeMap<String, String>) -> Result<Self, RecordError> {
        let shown = path.display().to_string();
        let mc = |source| RecordError::Mcap {
            path: shown.clone(),
            source,
        };
        let len = Rc::new(Cell::new(0));
        let counted = Counted {
            file,
            pos: 0,
            len: len.clone(),
        };
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // One compressing thread, this one: the recorder's CPU is what it measures.
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES))
            .profile("ros2")
            .library(format!("servoloop {}", env!("CARGO_PKG_VERSION")));
        // The header on disk before the first tick: a disk too full for it fails here, and
        // the file is removed rather than left empty.
        let made = (|| {
            let mut writer = options.create(BufWriter::new(counted)).map_err(mc)?;
            let mut channel_ids = [0u16; CHANNELS.len()];
            for (i, c) in CHANNELS.iter().enumerate() {
                let schema = writer
                    .add_schema(c.schema, "ros2msg", (c.definition)().as_bytes())
                    .map_err(mc)?;
                channel_ids[i] = writer
                    .add_channel(schema, c.topic, "cdr", &BTreeMap::new())
                    .map_err(mc)?;
            }
            writer
                .write_metadata(&mcap::records::Metadata {
                    name: META_RUN.into(),
                    metadata: meta.clone(),
                })
                .map_err(mc)?;
            writer.flush().map_err(mc)?;
            Ok((writer, channel_ids))
        })();
        let (writer, channel_ids) = made?;
        let header_bytes = len.get();
        Ok(Self {
            writer,
            len,
            header_bytes,
            path: path.to_path_buf(),
            channel_ids,
            sequence: 0,
            ticks: 0,
            first_tick: None,
            last_tick: 0,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Bytes in the file so far (finished chunks: the one being filled is in memory).
    pub fn bytes(&self) -> u64 {
        self.len.get()
    }

    fn err(&self, source: mcap::McapError) -> RecordError {
        RecordError::Mcap {
            path: self.path.display().to_string(),
            source,
        }
    }

    /// Every message of one tick record.
    pub fn write_tick(&mut self, enc: &mut Encoder, r: &TickRecord) -> Result<(), RecordError> {
        let (writer, ids, seq) = (&mut self.writer, &self.channel_ids, &mut self.sequence);
        let written = enc.each(r, |m, data| {
            *seq = seq.wrapping_add(1);
            writer.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ids[m.channel],
                    sequence: *seq,
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                },
                data,
            )
        });
        written.map_err(|e| self.err(e))?;
        self.ticks += 1;
        self.first_tick.get_or_insert(r.tick);
        self.last_tick = r.tick;
        Ok(())
    }

    /// An obstacle table taken at the tick that woke at `wake_ns`.
    pub fn write_table(
        &mut self,
        enc: &mut Encoder,
        t: &TableRecord,
        wake_ns: u64,
    ) -> Result<(), RecordError> {
        let m = enc.table(t, wake_ns);
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: self.channel_ids[m.channel],
            sequence: self.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        self.writer
            .write_to_known_channel(&header, enc.bytes())
            .map_err(|e| self.err(e))
    }

    /// Closes a file whose write failed (a full disk, a file size limit), and removes it
    /// when not one tick of it reached the disk: a failed file every second must not leave
    /// a file every second. A file longer than its header and two chunks holds a finished
    /// chunk; a shorter one is read back to see. Whether it was removed.
    pub fn discard_if_tickless(self) -> bool {
        let path = self.path.clone();
        let short = self.len.get() <= self.header_bytes + 2 * CHUNK_BYTES;
        drop(self);
        let tickless =
            short && crate::recording::read(std::slice::from_ref(&path)).is_ok_and(|r| r.ticks.is_empty());
        tickless && std::fs::remove_file(&path).is_ok()
    }

    /// The final counts, the summary and the footer; the file is complete.
    pub fn finish(mut self, end: &BTreeMap<String, String>) -> Result<PathBuf, RecordError> {
        let mut end = end.clone();
        end.insert("ticks".into(), self.ticks.to_string());
        end.insert("first_tick".into(), self.first_tick.unwrap_or(0).to_string());
        end.insert("last_tick".into(), self.last_tick.to_string());
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: META_END.into(),
                metadata: end,
            })
            .map_err(|e| self.err(e))?;
        self.writer.finish().map_err(|e| self.err(e))?;
        let path = self.path.clone();
        let mut inner = self.writer.into_inner();
        inner.flush().map_err(|source| RecordError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Ok(path)
    }
}

/// Which recordings `dir` holds: files named `{prefix}*.mcap`, oldest first (the names
/// sort by time: see [`Rotation::next_name`]), with their sizes.
pub fn recordings(dir: &Path, prefix: &str) -> std::io::Result<Vec<(PathBuf, u64)>> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir)? {
        let e = e?;
        let name = e.file_name();
        let name = name.to_string_lossy();
        if name.starts_with(prefix) && name.ends_with(".mcap") {
            let meta = e.metadata()?;
            if meta.is_file() {
                out.push((e.path(), meta.len()));
            }
        }
    }
    out.sort();
    Ok(out)
}

/// The files to remove so that the `existing` recordings (oldest first) and one more of
/// up to `next_bytes` fit in `total_max_bytes`: the oldest first. Pure.
pub fn to_remove(existing: &[(PathBuf, u64)], next_bytes: u64, total_max_bytes: u64) -> Vec<PathBuf> {
    let mut total: u64 = existing.iter().map(|(_, n)| n).sum::<u64>() + next_bytes;
    let mut out = Vec::new();
    for (p, n) in existing {
        if total <= total_max_bytes {
            break;
        }
        total -= n;
        out.push(p.clone());
    }
    out
}

/// Where the files go and how large they may get.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rotation {
    pub dir: PathBuf,
    /// A file is closed and the next one started past this size.
    pub file_max_bytes: u64,
    /// The directory's recordings (of any run) are kept within this.
    pub total_max_bytes: u64,
    /// File names start with this (`servoloop-<robot>-`).
    pub prefix: String,
}

impl Rotation {
    /// The next file's name: the prefix, the run's start (UTC, sortable), the index.
    pub fn next_name(&self, run_start: &str, index: u32) -> PathBuf {
        self.dir
            .join(format!("{}{run_start}-{index:05}.mcap", self.prefix))
    }

    /// Removes the oldest recordings so that a new file fits; returns what it removed.
    pub fn make_room(&self) -> std::io::Result<Vec<PathBuf>> {
        let existing = recordings(&self.dir, &self.prefix)?;
        let gone = to_remove(&existing, self.file_max_bytes, self.total_max_bytes);
        for p in &gone {
            std::fs::remove_file(p)?;
        }
        Ok(gone)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_oldest_files_go_until_the_next_one_fits() {
        let f = |n: &str, b| (PathBuf::from(n), b);
        let existing = [f("a", 40), f("b", 40), f("c", 40)];
        assert!(to_remove(&existing, 40, 160).is_empty());
        assert_eq!(to_remove(&existing, 40, 150), [PathBuf::from("a")]);
        assert_eq!(
            to_remove(&existing, 40, 80),
            [PathBuf::from("a"), PathBuf::from("b")]
        );
        // Never more than all of them, even when one file alone is over the bound.
        assert_eq!(to_remove(&existing, 500, 100).len(), 3);
    }
}
