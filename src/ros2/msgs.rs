//! The ROS 2 messages the bridge speaks, as CDR (XCDR1, little-endian) both ways.
//!
//! Decoding borrows strings from the received bytes and keeps sequences in fixed arrays
//! of [`MAX_ITEMS`]: nothing is allocated, and a sequence longer than a robot can have
//! is an error ([`CdrError::Length`]), as are a truncated message, a string without its
//! NUL, and bytes after the last field beyond the 4-byte padding ROS 2 may add.
//! Whether the values make sense (finite, a known frame, known joints) is the bridge's
//! question, not the decoder's.

use super::cdr::{CdrError, CdrReader, CdrWriter};
use crate::contract::MAX_JOINTS;

/// The longest sequence decoded: a robot's joints.
pub const MAX_ITEMS: usize = MAX_JOINTS;
/// The most dimensions of a `Float64MultiArray` layout decoded.
pub const MAX_DIMS: usize = 4;

/// A message type: its full ROS 2 name, its CDR both ways.
pub trait Message<'a>: Sized {
    const TYPE: &'static str;
    fn encode(&self, w: &mut CdrWriter<'_>);
    fn decode_from(r: &mut CdrReader<'a>) -> Result<Self, CdrError>;
    /// A whole message: the encapsulation header, the fields, at most the padding.
    fn decode(bytes: &'a [u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(bytes)?;
        let m = Self::decode_from(&mut r)?;
        r.finish()?;
        Ok(m)
    }
}

/// The name a DDS-derived middleware gives a type: `geometry_msgs::msg::dds_::TwistStamped_`
/// (what rmw_zenoh puts in keys and tokens).
pub fn dds_type_name(full: &str) -> String {
    match full.rsplit_once('/') {
        Some((package, name)) => format!("{}::dds_::{name}_", package.replace('/', "::")),
        None => full.to_string(),
    }
}

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// From nanoseconds since an epoch (before 1970 or past 2038: clamped).
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: (ns / 1_000_000_000).min(i32::MAX as u64) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Header<'a> {
    pub stamp: Time,
    pub frame_id: &'a str,
}

impl<'a> Header<'a> {
    fn encode(&self, w: &mut CdrWriter<'_>) {
        w.i32(self.stamp.sec);
        w.u32(self.stamp.nanosec);
        w.string(self.frame_id);
    }
    fn decode(r: &mut CdrReader<'a>) -> Result<Self, CdrError> {
        Ok(Self {
            stamp: Time {
                sec: r.i32()?,
                nanosec: r.u32()?,
            },
            frame_id: r.string()?,
        })
    }
}

/// A bounded sequence, stored in place: the first `len` of `items`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounded<T: Copy + Default, const N: usize> {
    pub items: [T; N],
    pub len: usize,
}

impl<T: Copy + Default, const N: usize> Default for Bounded<T, N> {
    fn default() -> Self {
        Self {
            items: [T::default(); N],
            len: 0,
        }
    }
}

impl<T: Copy + Default, const N: usize> Bounded<T, N> {
    /// The first `N` of `v` (the rest is dropped: the encoder's inputs are never longer).
    pub fn from_slice(v: &[T]) -> Self {
        let len = v.len().min(N);
        let mut items = [T::default(); N];
        items[..len].copy_from_slice(&v[..len]);
        Self { items, len }
    }
    pub fn as_slice(&self) -> &[T] {
        &self.items[..self.len]
    }
}

pub type Floats = Bounded<f64, MAX_ITEMS>;
pub type Names<'a> = Bounded<&'a str, MAX_ITEMS>;

fn write_floats(w: &mut CdrWriter<'_>, v: &Floats) {
    w.f64_seq(v.as_slice());
}
fn read_floats(r: &mut CdrReader<'_>) -> Result<Floats, CdrError> {
    let mut v = Floats::default();
    v.len = r.f64_seq(&mut v.items)?;
    Ok(v)
}
fn write_names(w: &mut CdrWriter<'_>, v: &Names<'_>) {
    w.string_seq(v.as_slice().iter().copied());
}
fn read_names<'a>(r: &mut CdrReader<'a>) -> Result<Names<'a>, CdrError> {
    // A string is at least its 4-byte length and its NUL.
    let mut v = Names {
        len: r.count(MAX_ITEMS, 5)?,
        ..Default::default()
    };
    for s in &mut v.items[..v.len] {
        *s = r.string()?;
    }
    Ok(v)
}
fn read3(r: &mut CdrReader<'_>) -> Result<[f64; 3], CdrError> {
    Ok([r.f64()?, r.f64()?, r.f64()?])
}

/// `geometry_msgs/msg/TwistStamped`: `linear` (m/s) and `angular` (rad/s).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TwistStamped<'a> {
    pub header: Header<'a>,
    pub linear: [f64; 3],
    pub angular: [f64; 3],
}

impl<'a> Message<'a> for TwistStamped<'a> {
    const TYPE: &'static str = "geometry_msgs/msg/TwistStamped";
    fn encode(&self, w: &mut CdrWriter<'_>) {
        self.header.encode(w);
        w.f64_array(&self.linear);
        w.f64_array(&self.angular);
    }
    fn decode_from(r: &mut CdrReader<'a>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            linear: read3(r)?,
            angular: read3(r)?,
        })
    }
}

/// `geometry_msgs/msg/PoseStamped`: `position` (m), `orientation` `[x, y, z, w]`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PoseStamped<'a> {
    pub header: Header<'a>,
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

impl<'a> Message<'a> for PoseStamped<'a> {
    const TYPE: &'static str = "geometry_msgs/msg/PoseStamped";
    fn encode(&self, w: &mut CdrWriter<'_>) {
        self.header.encode(w);
        w.f64_array(&self.position);
        w.f64_array(&self.orientation);
    }
    fn decode_from(r: &mut CdrReader<'a>) -> Result<Self, CdrError> {
        let header = Header::decode(r)?;
        let position = read3(r)?;
        let mut orientation = [0.0; 4];
        r.f64_array(&mut orientation)?;
        Ok(Self {
            header,
            position,
            orientation,
        })
    }
}

/// `control_msgs/msg/JointJog`: joints by name, `velocities` (rad/s) or `displacements`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointJog<'a> {
    pub header: Header<'a>,
    pub joint_names: Names<'a>,
    pub displacements: Floats,
    pub velocities: Floats,
    pub duration: f64,
}

impl<'a> Message<'a> for JointJog<'a> {
    const TYPE: &'static str = "control_msgs/msg/JointJog";
    fn encode(&self, w: &mut CdrWriter<'_>) {
        self.header.encode(w);
        write_names(w, &self.joint_names);
        write_floats(w, &self.displacements);
        write_floats(w, &self.velocities);
        w.f64(self.duration);
    }
    fn decode_from(r: &mut CdrReader<'a>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            joint_names: read_names(r)?,
            displacements: read_floats(r)?,
            velocities: read_floats(r)?,
            duration: r.f64()?,
        })
    }
}

/// `sensor_msgs/msg/JointState`: joints by name, `position` (rad), `velocity` (rad/s).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointStateMsg<'a> {
    pub header: Header<'a>,
    pub name: Names<'a>,
    pub position: Floats,
    pub velocity: Floats,
    pub effort: Floats,
}

impl<'a> Message<'a> for JointStateMsg<'a> {
    const TYPE: &'static str = "sensor_msgs/msg/JointState";
    fn encode(&self, w: &mut CdrWriter<'_>) {
        self.header.encode(w);
        write_names(w, &self.name);
        write_floats(w, &self.position);
        write_floats(w, &self.velocity);
        write_floats(w, &self.effort);
    }
    fn decode_from(r: &mut CdrReader<'a>) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::decode(r)?,
            name: read_names(r)?,
            position: read_floats(r)?,
            velocity: read_floats(r)?,
            effort: read_floats(r)?,
        })
    }
}

/// `std_msgs/msg/Int8`: the bridge's status topic (a contract status code).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Int8 {
    pub data: i8,
}

impl<'a> Message<'a> for Int8 {
    const TYPE: &'static str = "std_msgs/msg/Int8";
    fn encode(&self, w: &mut CdrWriter<'_>) {
        w.i8(self.data);
    }
    fn decode_from(r: &mut CdrReader<'a>) -> Result<Self, CdrError> {
        Ok(Self { data: r.i8()? })
    }
}

/// `std_msgs/msg/MultiArrayDimension`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Dimension<'a> {
    pub label: &'a str,
    pub size: u32,
    pub stride: u32,
}

/// `std_msgs/msg/Float64MultiArray`: what ros2_control's forward command controllers
/// take, `data` in the controller's joint order.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Float64MultiArray<'a> {
    pub dim: Bounded<Dimension<'a>, MAX_DIMS>,
    pub data_offset: u32,
    pub data: Floats,
}

impl<'a> Message<'a> for Float64MultiArray<'a> {
    const TYPE: &'static str = "std_msgs/msg/Float64MultiArray";
    fn encode(&self, w: &mut CdrWriter<'_>) {
        w.u32(self.dim.len as u32);
        for d in self.dim.as_slice() {
            w.string(d.label);
            w.u32(d.size);
            w.u32(d.stride);
        }
        w.u32(self.data_offset);
        write_floats(w, &self.data);
    }
    fn decode_from(r: &mut CdrReader<'a>) -> Result<Self, CdrError> {
        // A dimension is at least a 5-byte string and two u32.
        let mut dim = Bounded::<Dimension<'a>, MAX_DIMS> {
            len: r.count(MAX_DIMS, 13)?,
            ..Default::default()
        };
        for d in &mut dim.items[..dim.len] {
            *d = Dimension {
                label: r.string()?,
                size: r.u32()?,
                stride: r.u32()?,
            };
        }
        Ok(Self {
            dim,
            data_offset: r.u32()?,
            data: read_floats(r)?,
        })
    }
}

/// A message's CDR into `buf` (cleared first; the buffer is reused, so after its first
/// growth encoding allocates nothing).
pub fn encode_into<'a, M: Message<'a>>(m: &M, buf: &mut Vec<u8>) {
    let mut w = CdrWriter::start(buf);
    m.encode(&mut w);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roundtrip<'a, M: Message<'a> + PartialEq + std::fmt::Debug>(m: &M, buf: &'a mut Vec<u8>) {
        encode_into(m, buf);
        assert_eq!(&M::decode(buf).unwrap(), m);
    }

    fn twist() -> TwistStamped<'static> {
        TwistStamped {
            header: Header {
                stamp: Time { sec: 3, nanosec: 4 },
                frame_id: "base_link",
            },
            linear: [0.1, 0.2, 0.3],
            angular: [-1.0, 0.0, 1.0],
        }
    }

    #[test]
    fn every_message_reads_back_what_it_wrote() {
        roundtrip(&twist(), &mut Vec::new());
        let js = JointStateMsg {
            name: Names::from_slice(&["a", "b"]),
            position: Floats::from_slice(&[1.0, 2.0]),
            ..Default::default()
        };
        roundtrip(&js, &mut Vec::new());
        let jog = JointJog {
            joint_names: Names::from_slice(&["joint_1"]),
            velocities: Floats::from_slice(&[0.5]),
            duration: 0.1,
            ..Default::default()
        };
        roundtrip(&jog, &mut Vec::new());
        roundtrip(&Int8 { data: -5 }, &mut Vec::new());
        let fa = Float64MultiArray {
            dim: Bounded::from_slice(&[Dimension {
                label: "joints",
                size: 6,
                stride: 6,
            }]),
            data: Floats::from_slice(&[1.0; 6]),
            ..Default::default()
        };
        roundtrip(&fa, &mut Vec::new());
        roundtrip(&PoseStamped::default(), &mut Vec::new());
    }

    /// Every strict prefix of a message is refused, never read as a shorter message.
    #[test]
    fn every_truncation_of_a_message_is_an_error() {
        let mut buf = Vec::new();
        encode_into(&twist(), &mut buf);
        for n in 0..buf.len() {
            assert!(TwistStamped::decode(&buf[..n]).is_err(), "{n} bytes");
        }
        buf.extend([0; 3]);
        assert!(TwistStamped::decode(&buf).is_ok(), "padding to 4 bytes");
        buf.push(0);
        assert_eq!(TwistStamped::decode(&buf), Err(CdrError::Trailing(4)));
    }

    #[test]
    fn hostile_lengths_and_strings_are_errors() {
        // A frame_id whose length runs past the end, one without its NUL, one with a NUL
        // inside, and one that is not UTF-8.
        let frame = |len: u32, text: &[u8]| {
            let mut b = super::super::cdr::HEADER_LE.to_vec();
            b.extend([0u8; 8]);
            b.extend(len.to_le_bytes());
            b.extend(text);
            b
        };
        assert!(matches!(
            TwistStamped::decode(&frame(u32::MAX, b"a\0")),
            Err(CdrError::Length(_))
        ));
        assert!(matches!(
            Header::decode(&mut CdrReader::new(&frame(2, b"ab")).unwrap()),
            Err(CdrError::String(_))
        ));
        assert!(matches!(
            Header::decode(&mut CdrReader::new(&frame(3, b"a\0\0")).unwrap()),
            Err(CdrError::String(_))
        ));
        assert!(matches!(
            Header::decode(&mut CdrReader::new(&frame(2, b"\xff\0")).unwrap()),
            Err(CdrError::String(_))
        ));
        // More names than a robot has joints.
        let js = JointStateMsg {
            name: Names::from_slice(&["j"; MAX_ITEMS]),
            ..Default::default()
        };
        let mut buf = Vec::new();
        encode_into(&js, &mut buf);
        assert!(JointStateMsg::decode(&buf).is_ok());
        let mut w = CdrWriter::start(&mut buf);
        js.header.encode(&mut w);
        w.string_seq(["j"; MAX_ITEMS + 1].into_iter());
        assert!(matches!(JointStateMsg::decode(&buf), Err(CdrError::Length(9))));
    }

    #[test]
    fn dds_names_put_dds_between_the_package_and_the_type() {
        assert_eq!(
            dds_type_name("geometry_msgs/msg/TwistStamped"),
            "geometry_msgs::msg::dds_::TwistStamped_"
        );
    }
}
