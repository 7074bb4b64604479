//! `servoloop ros2-msg`: the bridge's ROS 2 messages as JSON, both ways, and their type
//! hashes. What a user runs to see what the bridge makes of a message, and what the
//! Python suite holds against rosbags. The JSON has the messages' own field names and
//! nesting (`{"header": {"stamp": {"sec", "nanosec"}, "frame_id"}, "twist": {...}}`).

use crate::ros2::cdr::CdrError;
use crate::ros2::msgs::*;
use crate::ros2::typehash;
use serde_json::{Value, json};

/// The message types `ros2-msg` and the bridge speak.
pub const TYPES: [&str; 6] = [
    TwistStamped::TYPE,
    PoseStamped::TYPE,
    JointJog::TYPE,
    JointStateMsg::TYPE,
    Int8::TYPE,
    Float64MultiArray::TYPE,
];

/// Each type with its DDS name and RIHS01 hash (`ros2-msg --types`).
pub fn types_json() -> Value {
    Value::Array(
        TYPES
            .iter()
            .map(|t| {
                json!({
                    "type": t,
                    "dds_name": dds_type_name(t),
                    "hash": typehash::rihs01(t),
                })
            })
            .collect(),
    )
}

/// Why a message could not be converted.
#[derive(Debug, thiserror::Error)]
pub enum MsgError {
    #[error("unknown type {0:?} (known: {types})", types = TYPES.join(", "))]
    Type(String),
    #[error("CDR: {0}")]
    Cdr(#[from] CdrError),
    #[error("JSON: {0}")]
    Json(String),
}

fn time_json(t: Time) -> Value {
    json!({"sec": t.sec, "nanosec": t.nanosec})
}
fn header_json(h: &Header<'_>) -> Value {
    json!({"stamp": time_json(h.stamp), "frame_id": h.frame_id})
}
fn xyz(v: &[f64]) -> Value {
    json!({"x": v[0], "y": v[1], "z": v[2]})
}

/// CDR bytes of type `ty` as JSON.
pub fn decode(ty: &str, bytes: &[u8]) -> Result<Value, MsgError> {
    Ok(match ty {
        TwistStamped::TYPE => {
            let m = TwistStamped::decode(bytes)?;
            json!({"header": header_json(&m.header),
                   "twist": {"linear": xyz(&m.linear), "angular": xyz(&m.angular)}})
        }
        PoseStamped::TYPE => {
            let m = PoseStamped::decode(bytes)?;
            let o = m.orientation;
            json!({"header": header_json(&m.header),
                   "pose": {"position": xyz(&m.position),
                            "orientation": {"x": o[0], "y": o[1], "z": o[2], "w": o[3]}}})
        }
        JointJog::TYPE => {
            let m = JointJog::decode(bytes)?;
            json!({"header": header_json(&m.header), "joint_names": m.joint_names.as_slice(),
                   "displacements": m.displacements.as_slice(), "velocities": m.velocities.as_slice(),
                   "duration": m.duration})
        }
        JointStateMsg::TYPE => {
            let m = JointStateMsg::decode(bytes)?;
            json!({"header": header_json(&m.header), "name": m.name.as_slice(),
                   "position": m.position.as_slice(), "velocity": m.velocity.as_slice(),
                   "effort": m.effort.as_slice()})
        }
        Int8::TYPE => json!({"data": Int8::decode(bytes)?.data}),
        Float64MultiArray::TYPE => {
            let m = Float64MultiArray::decode(bytes)?;
            let dim: Vec<Value> = m
                .dim
                .as_slice()
                .iter()
                .map(|d| json!({"label": d.label, "size": d.size, "stride": d.stride}))
                .collect();
            json!({"layout": {"dim": dim, "data_offset": m.data_offset}, "data": m.data.as_slice()})
        }
        other => return Err(MsgError::Type(other.to_string())),
    })
}

fn get<'v>(v: &'v Value, path: &str) -> Result<&'v Value, MsgError> {
    path.split('.')
        .try_fold(v, |v, k| v.get(k))
        .ok_or_else(|| MsgError::Json(format!("missing {path}")))
}
fn num(v: &Value, path: &str) -> Result<f64, MsgError> {
    get(v, path)?
        .as_f64()
        .ok_or_else(|| MsgError::Json(format!("{path}: not a number")))
}
fn int<T: TryFrom<i64>>(v: &Value, path: &str) -> Result<T, MsgError> {
    get(v, path)?
        .as_i64()
        .and_then(|i| T::try_from(i).ok())
        .ok_or_else(|| MsgError::Json(format!("{path}: not an integer in range")))
}
fn text<'v>(v: &'v Value, path: &str) -> Result<&'v str, MsgError> {
    get(v, path)?
        .as_str()
        .ok_or_else(|| MsgError::Json(format!("{path}: not a string")))
}
fn list<'v>(v: &'v Value, path: &str, max: usize) -> Result<&'v [Value], MsgError> {
    let a = get(v, path)?
        .as_array()
        .ok_or_else(|| MsgError::Json(format!("{path}: not a list")))?;
    if a.len() > max {
        return Err(MsgError::Json(format!("{path}: more than {max} items")));
    }
    Ok(a)
}
fn floats(v: &Value, path: &str) -> Result<Floats, MsgError> {
    let mut f = Floats::default();
    for (i, x) in list(v, path, MAX_ITEMS)?.iter().enumerate() {
        f.items[i] = x
            .as_f64()
            .ok_or_else(|| MsgError::Json(format!("{path}: not numbers")))?;
        f.len = i + 1;
    }
    Ok(f)
}
fn names<'v>(v: &'v Value, path: &str) -> Result<Names<'v>, MsgError> {
    let mut n = Names::default();
    for (i, x) in list(v, path, MAX_ITEMS)?.iter().enumerate() {
        n.items[i] = x
            .as_str()
            .ok_or_else(|| MsgError::Json(format!("{path}: not strings")))?;
        n.len = i + 1;
    }
    Ok(n)
}
fn header(v: &Value) -> Result<Header<'_>, MsgError> {
    Ok(Header {
        stamp: Time {
            sec: int(v, "header.stamp.sec")?,
            nanosec: int(v, "header.stamp.nanosec")?,
        },
        frame_id: text(v, "header.frame_id")?,
    })
}
fn vec3(v: &Value, path: &str) -> Result<[f64; 3], MsgError> {
    Ok([
        num(v, &format!("{path}.x"))?,
        num(v, &format!("{path}.y"))?,
        num(v, &format!("{path}.z"))?,
    ])
}

/// A message of type `ty` from its JSON, as CDR into `buf`.
pub fn encode(ty: &str, v: &Value, buf: &mut Vec<u8>) -> Result<(), MsgError> {
    match ty {
        TwistStamped::TYPE => encode_into(
            &TwistStamped {
                header: header(v)?,
                linear: vec3(v, "twist.linear")?,
                angular: vec3(v, "twist.angular")?,
            },
            buf,
        ),
        PoseStamped::TYPE => {
            let p = vec3(v, "pose.position")?;
            let o = |k: &str| num(v, &format!("pose.orientation.{k}"));
            encode_into(
                &PoseStamped {
                    header: header(v)?,
                    position: p,
                    orientation: [o("x")?, o("y")?, o("z")?, o("w")?],
                },
                buf,
            )
        }
        JointJog::TYPE => encode_into(
            &JointJog {
                header: header(v)?,
                joint_names: names(v, "joint_names")?,
                displacements: floats(v, "displacements")?,
                velocities: floats(v, "velocities")?,
                duration: num(v, "duration")?,
            },
            buf,
        ),
        JointStateMsg::TYPE => encode_into(
            &JointStateMsg {
                header: header(v)?,
                name: names(v, "name")?,
                position: floats(v, "position")?,
                velocity: floats(v, "velocity")?,
                effort: floats(v, "effort")?,
            },
            buf,
        ),
        Int8::TYPE => encode_into(
            &Int8 {
                data: int(v, "data")?,
            },
            buf,
        ),
        Float64MultiArray::TYPE => {
            let mut m = Float64MultiArray {
                data_offset: int(v, "layout.data_offset")?,
                data: floats(v, "data")?,
                ..Default::default()
            };
            for (i, d) in list(v, "layout.dim", MAX_DIMS)?.iter().enumerate() {
                m.dim.items[i] = Dimension {
                    label: text(d, "label")?,
                    size: int(d, "size")?,
                    stride: int(d, "stride")?,
                };
                m.dim.len = i + 1;
            }
            encode_into(&m, buf)
        }
        other => return Err(MsgError::Type(other.to_string())),
    }
    Ok(())
}

/// Lowercase hex, and back (the line format of `ros2-msg`).
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
pub fn unhex(s: &str) -> Option<Vec<u8>> {
    let s = s.trim();
    if !s.len().is_multiple_of(2) {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok())
        .collect()
}

/// Which way `ros2-msg` converts its lines.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Hex CDR in, JSON out.
    Decode,
    /// JSON in, hex CDR out.
    Encode,
}

/// One line converted: its output line, or why it could not be.
pub fn convert_line(ty: &str, dir: Direction, line: &str, buf: &mut Vec<u8>) -> Result<String, String> {
    match dir {
        Direction::Decode => unhex(line)
            .ok_or_else(|| "not hex".to_string())
            .and_then(|b| decode(ty, &b).map_err(|e| e.to_string()))
            .map(|v| v.to_string()),
        Direction::Encode => serde_json::from_str(line)
            .map_err(|e| e.to_string())
            .and_then(|v| encode(ty, &v, buf).map_err(|e| e.to_string()))
            .map(|()| hex(buf)),
    }
}

/// Every line of `input` converted into one line of `out` (a line that does not convert
/// becomes `{"error": ...}`, and the rest go on); how many failed.
pub fn convert_lines(
    ty: &str,
    dir: Direction,
    input: impl std::io::BufRead,
    out: &mut impl std::io::Write,
) -> std::io::Result<usize> {
    let (mut failed, mut buf) = (0, Vec::new());
    for line in input.lines() {
        match convert_line(ty, dir, &line?, &mut buf) {
            Ok(converted) => writeln!(out, "{converted}")?,
            Err(e) => {
                failed += 1;
                writeln!(out, "{}", json!({ "error": e }))?;
            }
        }
    }
    Ok(failed)
}

/// `servoloop ros2-msg`: the type hashes as JSON with `--types`, else every line of
/// `input` converted as `--decode` or `--encode` says; how many lines failed.
pub fn command(
    a: &crate::cli::args::Ros2MsgArgs,
    input: impl std::io::BufRead,
    out: &mut impl std::io::Write,
) -> Result<usize, crate::cli::ToolError> {
    if a.types {
        writeln!(out, "{}", types_json())?;
        return Ok(0);
    }
    let ty = a.msg_type.clone().unwrap_or_default();
    if !TYPES.contains(&ty.as_str()) {
        return Err(crate::cli::UsageError(format!("--type: {}", MsgError::Type(ty))).into());
    }
    let dir = if a.decode {
        Direction::Decode
    } else {
        Direction::Encode
    };
    Ok(convert_lines(&ty, dir, input, out)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_that_does_not_convert_becomes_an_error_line_and_the_rest_go_on() {
        let ty = Int8::TYPE;
        let input = "{\"data\": 5}\nnot json\n{\"data\": -1}\n";
        let mut out = Vec::new();
        let failed = convert_lines(ty, Direction::Encode, input.as_bytes(), &mut out).unwrap();
        assert_eq!(failed, 1);
        let lines: Vec<String> = String::from_utf8(out)
            .unwrap()
            .lines()
            .map(String::from)
            .collect();
        assert_eq!(lines.len(), 3);
        assert!(lines[1].starts_with("{\"error\":"), "{}", lines[1]);
        let mut back = Vec::new();
        let hexes = format!("{}\nzz\n{}\n", lines[0], lines[2]);
        let failed = convert_lines(ty, Direction::Decode, hexes.as_bytes(), &mut back).unwrap();
        assert_eq!(failed, 1);
        let back = String::from_utf8(back).unwrap();
        let back: Vec<&str> = back.lines().collect();
        assert_eq!(back[0], "{\"data\":5}");
        assert_eq!(back[1], "{\"error\":\"not hex\"}");
        assert_eq!(back[2], "{\"data\":-1}");
    }

    #[test]
    fn json_survives_cdr_for_every_type() {
        let samples = [
            json!({"header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": "tool0"},
                   "twist": {"linear": {"x": 0.1, "y": 0.2, "z": 0.3}, "angular": {"x": 0.0, "y": -1.0, "z": 1e-300}}}),
            json!({"header": {"stamp": {"sec": -1, "nanosec": 0}, "frame_id": ""},
                   "pose": {"position": {"x": 1.0, "y": 2.0, "z": 3.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}),
            json!({"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "b"}, "joint_names": ["j1", "j2"],
                   "displacements": [], "velocities": [0.5, -0.5], "duration": 0.0}),
            json!({"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}, "name": ["a"],
                   "position": [1.0], "velocity": [], "effort": []}),
            json!({"data": -128}),
            json!({"layout": {"dim": [{"label": "joints", "size": 6, "stride": 6}], "data_offset": 0},
                   "data": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]}),
        ];
        let mut buf = Vec::new();
        for (ty, v) in TYPES.iter().zip(&samples) {
            encode(ty, v, &mut buf).unwrap();
            assert_eq!(&decode(ty, &buf).unwrap(), v, "{ty}");
            assert_eq!(unhex(&hex(&buf)).unwrap(), buf);
        }
        assert!(matches!(
            decode("std_msgs/msg/Bool", &buf),
            Err(MsgError::Type(_))
        ));
        assert!(unhex("0g").is_none());
    }
}
