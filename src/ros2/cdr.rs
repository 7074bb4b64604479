//! CDR as ROS 2 writes it (XCDR1, little-endian, the `00 01 00 00` encapsulation
//! header): each primitive aligned to its own size, counted from the first byte after the
//! header; a string is a `u32` length that counts its terminating NUL, the bytes, the NUL;
//! a sequence is a `u32` count and its elements; a fixed array is its elements.
//!
//! Written by hand rather than with a serde CDR crate: the recorder and the ROS 2 bridge
//! write every message into one reused buffer and read strings and sequences borrowed
//! from the received bytes (no allocation per message), and the handful of message types
//! they carry need nothing more. The Python suite checks the bytes against rosbags' own
//! serializer and deserializer.

/// The encapsulation header of little-endian plain CDR.
pub const HEADER_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Appends CDR to a buffer it does not own (cleared by [`CdrWriter::start`]).
pub struct CdrWriter<'a> {
    buf: &'a mut Vec<u8>,
}

impl<'a> CdrWriter<'a> {
    /// Clears `buf` and writes the encapsulation header.
    pub fn start(buf: &'a mut Vec<u8>) -> Self {
        buf.clear();
        buf.extend_from_slice(&HEADER_LE);
        Self { buf }
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - HEADER_LE.len();
        let pad = (n - pos % n) % n;
        self.buf.extend(std::iter::repeat_n(0u8, pad));
    }

    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    pub fn i8(&mut self, v: i8) {
        self.buf.push(v as u8);
    }
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u64(&mut self, v: u64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    /// A `float64[]` (unbounded sequence).
    pub fn f64_seq(&mut self, v: &[f64]) {
        self.u32(v.len() as u32);
        for &x in v {
            self.f64(x);
        }
    }
    /// A `float64[N]` (fixed array: no count).
    pub fn f64_array(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }
    /// A `uint8[]`.
    pub fn bytes(&mut self, v: &[u8]) {
        self.u32(v.len() as u32);
        self.buf.extend_from_slice(v);
    }
    pub fn string_seq<'s>(&mut self, v: impl ExactSizeIterator<Item = &'s str>) {
        self.u32(v.len() as u32);
        for s in v {
            self.string(s);
        }
    }
    /// `builtin_interfaces/Time` from CLOCK_MONOTONIC ns (or any ns count).
    pub fn time(&mut self, ns: u64) {
        self.i32((ns / 1_000_000_000).min(i32::MAX as u64) as i32);
        self.u32((ns % 1_000_000_000) as u32);
    }
    /// `std_msgs/Header`.
    pub fn header(&mut self, ns: u64, frame_id: &str) {
        self.time(ns);
        self.string(frame_id);
    }
}

/// Why a CDR message could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    #[error("not little-endian plain CDR (header {0:02x?})")]
    Header([u8; 4]),
    #[error("ends at byte {0}, inside a field")]
    Truncated(usize),
    #[error("a sequence of {0} elements, more than the message can hold")]
    Length(u32),
    #[error("a string at byte {0} without its terminating NUL, or not UTF-8")]
    String(usize),
    #[error("{0} bytes after the last field")]
    Trailing(usize),
}

/// Reads CDR written as [`CdrWriter`] writes it.
pub struct CdrReader<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    pub fn new(data: &'a [u8]) -> Result<Self, CdrError> {
        let head: [u8; 4] = data
            .get(..4)
            .and_then(|h| h.try_into().ok())
            .ok_or(CdrError::Truncated(data.len()))?;
        if head != HEADER_LE {
            return Err(CdrError::Header(head));
        }
        Ok(Self {
            data: &data[4..],
            pos: 0,
        })
    }

    fn take(&mut self, align: usize, n: usize) -> Result<&'a [u8], CdrError> {
        let start = self.pos.div_ceil(align) * align;
        let end = start.checked_add(n).ok_or(CdrError::Truncated(self.pos + 4))?;
        let s = self
            .data
            .get(start..end)
            .ok_or(CdrError::Truncated(self.data.len() + 4))?;
        self.pos = end;
        Ok(s)
    }

    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take(1, 1)?[0])
    }
    pub fn i8(&mut self) -> Result<i8, CdrError> {
        Ok(self.take(1, 1)?[0] as i8)
    }
    pub fn u32(&mut self) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(
            self.take(4, 4)?.try_into().unwrap_or_default(),
        ))
    }
    pub fn i32(&mut self) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(
            self.take(4, 4)?.try_into().unwrap_or_default(),
        ))
    }
    pub fn u64(&mut self) -> Result<u64, CdrError> {
        Ok(u64::from_le_bytes(
            self.take(8, 8)?.try_into().unwrap_or_default(),
        ))
    }
    pub fn f64(&mut self) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(
            self.take(8, 8)?.try_into().unwrap_or_default(),
        ))
    }
    /// A `float64[N]` into `out` (exactly `out.len()` values).
    pub fn f64_array(&mut self, out: &mut [f64]) -> Result<(), CdrError> {
        for x in out.iter_mut() {
            *x = self.f64()?;
        }
        Ok(())
    }
    /// A string, borrowed: its length counts the NUL, which must be there, and nothing
    /// before it may be NUL or invalid UTF-8.
    pub fn string(&mut self) -> Result<&'a str, CdrError> {
        let at = self.pos + 4;
        let n = self.u32()?;
        if n as usize > self.data.len() {
            return Err(CdrError::Length(n));
        }
        let raw = self.take(1, n as usize)?;
        match raw.split_last() {
            Some((0, text)) if !text.contains(&0) => {
                std::str::from_utf8(text).map_err(|_| CdrError::String(at))
            }
            _ => Err(CdrError::String(at)),
        }
    }
    /// A sequence's element count, refused above `max` (what the receiver can hold) or
    /// above what the bytes left could hold at `min_size` bytes an element.
    pub fn count(&mut self, max: usize, min_size: usize) -> Result<usize, CdrError> {
        let n = self.u32()?;
        let room = (self.data.len() - self.pos.min(self.data.len())) / min_size.max(1);
        if n as usize > max || n as usize > room {
            return Err(CdrError::Length(n));
        }
        Ok(n as usize)
    }
    /// A `float64[]` into the front of `out`: its length, or an error when longer.
    pub fn f64_seq(&mut self, out: &mut [f64]) -> Result<usize, CdrError> {
        let n = self.count(out.len(), 8)?;
        self.f64_array(&mut out[..n])?;
        Ok(n)
    }
    /// The message ends here: the bytes after the last field are at most the padding
    /// rosbags and Fast CDR add to round the message to 4 bytes.
    pub fn finish(&self) -> Result<(), CdrError> {
        let left = self.data.len().saturating_sub(self.pos);
        if left > 3 {
            return Err(CdrError::Trailing(left));
        }
        Ok(())
    }
    /// A `uint8[]`, borrowed.
    pub fn bytes(&mut self) -> Result<&'a [u8], CdrError> {
        let n = self.u32()?;
        if n as usize > self.data.len() {
            return Err(CdrError::Length(n));
        }
        self.take(1, n as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_align_to_their_size_after_the_header() {
        let mut buf = Vec::new();
        let mut w = CdrWriter::start(&mut buf);
        w.u8(7);
        w.f64(1.5);
        w.string("ab");
        w.u32(9);
        // header, u8, 7 pad bytes, f64, u32 len 3, "ab\0", 1 pad byte, u32.
        let mut want = HEADER_LE.to_vec();
        want.push(7);
        want.extend([0; 7]);
        want.extend(1.5f64.to_le_bytes());
        want.extend(3u32.to_le_bytes());
        want.extend(b"ab\0");
        want.push(0);
        want.extend(9u32.to_le_bytes());
        assert_eq!(buf, want);
    }

    #[test]
    fn what_the_writer_writes_the_reader_reads_and_truncation_is_an_error() {
        let mut buf = Vec::new();
        let mut w = CdrWriter::start(&mut buf);
        w.u32(3);
        w.u64(u64::MAX - 1);
        w.f64_array(&[1.0, -2.0]);
        w.bytes(&[1, 2, 3]);
        let mut r = CdrReader::new(&buf).unwrap();
        assert_eq!(r.u32().unwrap(), 3);
        assert_eq!(r.u64().unwrap(), u64::MAX - 1);
        let mut a = [0.0; 2];
        r.f64_array(&mut a).unwrap();
        assert_eq!(a, [1.0, -2.0]);
        assert_eq!(r.bytes().unwrap(), &[1, 2, 3]);
        assert!(matches!(r.u32(), Err(CdrError::Truncated(_))));
        assert!(matches!(CdrReader::new(&[0, 0, 0, 0]), Err(CdrError::Header(_))));
        let mut r = CdrReader::new(&buf[..10]).unwrap();
        r.u32().unwrap();
        assert!(r.u64().is_err());
    }
}
