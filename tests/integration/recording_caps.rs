//! Recordings nobody's recorder wrote, through `servoloop replay`: every length a file
//! declares is bounded by what a servoloop recording holds before anything of that length
//! is allocated or decompressed (`recording::reader::MAX_RECORD_BYTES`), and the URDF a
//! recording stores gets a URDF file's cap. Each refused with the file's name, exit 2.

use crate::common::{TempDir, assert_refused, servoloop};
use servoloop::recording::file::META_RUN;
use servoloop::recording::messages::{CHANNELS, TICK};
use std::io::Write as _;
use std::os::unix::process::CommandExt as _;
use std::path::Path;

/// The address space `replay` gets in these tests: a real replay of 10,000 ticks runs in
/// 64 MiB of it (`ulimit -v 65536`), so 256 MiB is room to spare, and a quarter of the
/// 1 GiB message the bomb holds.
const ADDRESS_SPACE: u64 = 256 << 20;

/// One MCAP record: opcode, length, body.
fn record(out: &mut Vec<u8>, op: u8, body: &[u8]) {
    out.push(op);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
}

fn string(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

/// A file that reads as a servoloop recording up to its first chunk (the header, the tick
/// channel, the run's metadata), then one zstd chunk holding a single tick message of
/// `message_bytes` zeros (compressed as it is produced: the test never holds it), the
/// chunk's header declaring `declared` bytes uncompressed (`None`: the truth).
fn bomb(path: &Path, message_bytes: u64, declared: Option<u64>) -> u64 {
    let mut f = Vec::new();
    f.extend_from_slice(mcap::MAGIC);
    let mut body = Vec::new();
    string(&mut body, "ros2");
    string(&mut body, "hostile");
    record(&mut f, 0x01, &body); // Header
    body.clear();
    body.extend_from_slice(&1u16.to_le_bytes());
    string(&mut body, CHANNELS[TICK].schema);
    string(&mut body, "ros2msg");
    body.extend_from_slice(&0u32.to_le_bytes());
    record(&mut f, 0x03, &body); // Schema, empty definition
    body.clear();
    body.extend_from_slice(&1u16.to_le_bytes());
    body.extend_from_slice(&1u16.to_le_bytes());
    string(&mut body, CHANNELS[TICK].topic);
    string(&mut body, "cdr");
    body.extend_from_slice(&0u32.to_le_bytes());
    record(&mut f, 0x04, &body); // Channel, no metadata
    body.clear();
    string(&mut body, META_RUN);
    let mut map = Vec::new();
    string(&mut map, "servoloop_version");
    string(&mut map, "0");
    body.extend_from_slice(&(map.len() as u32).to_le_bytes());
    body.extend_from_slice(&map);
    record(&mut f, 0x0C, &body); // Metadata

    let mut message = Vec::new();
    message.push(0x05);
    message.extend_from_slice(&(2 + 4 + 8 + 8 + message_bytes).to_le_bytes());
    message.extend_from_slice(&1u16.to_le_bytes());
    message.extend_from_slice(&0u32.to_le_bytes());
    message.extend_from_slice(&[0u8; 16]);
    let mut z = zstd::stream::Encoder::new(Vec::new(), 3).unwrap();
    z.write_all(&message).unwrap();
    let zeros = vec![0u8; 1 << 20];
    let mut left = message_bytes;
    while left > 0 {
        let n = left.min(zeros.len() as u64) as usize;
        z.write_all(&zeros[..n]).unwrap();
        left -= n as u64;
    }
    let compressed = z.finish().unwrap();
    let uncompressed = message.len() as u64 + message_bytes;
    body.clear();
    body.extend_from_slice(&[0u8; 16]); // start and end times
    body.extend_from_slice(&declared.unwrap_or(uncompressed).to_le_bytes());
    body.extend_from_slice(&0u32.to_le_bytes()); // no CRC
    string(&mut body, "zstd");
    body.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
    body.extend_from_slice(&compressed);
    record(&mut f, 0x06, &body); // Chunk
    record(&mut f, 0x0F, &0u32.to_le_bytes()); // Data end
    std::fs::write(path, &f).unwrap();
    f.len() as u64
}

/// `servoloop replay FILE` in `ADDRESS_SPACE`: exit code and stderr.
fn replay_bounded(file: &Path) -> (Option<i32>, String) {
    let mut cmd = servoloop();
    cmd.arg("replay").arg(file);
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            let lim = libc::rlimit {
                rlim_cur: ADDRESS_SPACE,
                rlim_max: ADDRESS_SPACE,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let out = cmd.output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The probe's bomb, scaled to a test: a file of a few tens of KiB whose one chunk holds a
/// 1 GiB message. Refused by the chunk's declared size before anything is decompressed,
/// in an address space a quarter of the message's size (an allocation of it would abort).
#[test]
fn a_chunk_that_decompresses_past_what_a_recording_holds_is_refused_before_it_is_read() {
    let dir = TempDir::new("zstd-bomb");
    let file = dir.0.join("bomb.mcap");
    let size = bomb(&file, 1 << 30, None);
    assert!(size < 1 << 20, "the bomb is small on disk: {size} bytes");
    let (code, stderr) = replay_bounded(&file);
    // The message's 1 GiB, its record's opcode and length (9 bytes) and header (22).
    let declared = format!("a chunk declares {} bytes uncompressed", (1u64 << 30) + 31);
    assert_refused(
        code,
        &stderr,
        &[file.to_str().unwrap(), &declared, "hold at most 8388608 bytes"],
    );
}

/// The same message in a chunk whose header lies (it declares 1 KiB): the message record's
/// own length is refused before it is decompressed.
#[test]
fn a_record_longer_than_what_a_recording_holds_is_refused_whatever_its_chunk_declares() {
    let dir = TempDir::new("zstd-liar");
    let file = dir.0.join("liar.mcap");
    bomb(&file, 1 << 30, Some(1024));
    let (code, stderr) = replay_bounded(&file);
    assert_refused(
        code,
        &stderr,
        &[file.to_str().unwrap(), "hold at most 8388608 bytes"],
    );
}

/// A recording of the shipped Panda whose stored URDF is a comment past 4 MiB longer: the
/// recorded configuration is refused with the URDF file's cap, as `--urdf` refuses it.
#[test]
fn the_urdf_a_recording_stores_has_the_cap_of_a_urdf_file() {
    let dir = TempDir::new("recorded-urdf");
    let config = crate::common::shipped("panda");
    let mut meta = servoloop::recording::run_metadata(&config, "recorded-urdf");
    let urdf = meta
        .get_mut("urdf")
        .expect("the Panda's recording stores its URDF");
    urdf.push_str(&format!("<!--{}-->", "x".repeat(4 << 20)));
    let file = dir.0.join("urdf.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&file).unwrap())).unwrap();
    w.write_metadata(&mcap::records::Metadata {
        name: META_RUN.into(),
        metadata: meta,
    })
    .unwrap();
    w.finish().unwrap();
    drop(w);
    let (code, stderr) = replay_bounded(&file);
    assert_refused(
        code,
        &stderr,
        &[
            file.to_str().unwrap(),
            "recorded configuration",
            "larger than 4 MiB",
        ],
    );
}
