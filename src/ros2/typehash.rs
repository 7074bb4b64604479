//! RIHS01 type hashes (REP 2016): what a ROS 2 (Iron and later) participant puts in every
//! topic's key and discovery token, so a subscriber matches only a publisher of the same
//! type *definition*, not just the same name.
//!
//! The hash is `RIHS01_` and the hex SHA-256 of the type's description as JSON: the type
//! (its name and fields) and every type it refers to, directly or not, sorted by name;
//! each field as its name and its type (`type_id`, `capacity`, `string_capacity`,
//! `nested_type_name`); default values left out. The JSON is Python's `json.dumps` with
//! its default separators (`", "`, `": "`), which is what `rosidl` hashes.

use sha2::{Digest, Sha256};

/// `type_description_interfaces/msg/FieldType` identifiers of the field types used here.
pub mod field_type {
    pub const NESTED: u8 = 1;
    pub const INT8: u8 = 2;
    pub const UINT32: u8 = 7;
    pub const INT32: u8 = 6;
    pub const FLOAT64: u8 = 11;
    pub const STRING: u8 = 17;
    /// Added to an element type's identifier for an unbounded sequence (`float64[]`).
    pub const UNBOUNDED_SEQUENCE: u8 = 144;
}

use field_type::*;

/// One field of a message type: a primitive (its identifier) or a nested type (its name).
#[derive(Clone, Copy, Debug)]
pub struct Field {
    pub name: &'static str,
    pub type_id: u8,
    /// For [`NESTED`] (and sequences of it): the nested type's full name.
    pub nested: &'static str,
}

const fn f(name: &'static str, type_id: u8) -> Field {
    Field {
        name,
        type_id,
        nested: "",
    }
}
const fn n(name: &'static str, nested: &'static str) -> Field {
    Field {
        name,
        type_id: NESTED,
        nested,
    }
}
const fn seq(mut field: Field) -> Field {
    field.type_id += UNBOUNDED_SEQUENCE;
    field
}

/// A message type: its full name (`geometry_msgs/msg/TwistStamped`) and fields.
#[derive(Clone, Copy, Debug)]
pub struct TypeDef {
    pub name: &'static str,
    pub fields: &'static [Field],
}

/// Every message type the bridge speaks, and the types they are made of.
pub const TYPES: &[TypeDef] = &[
    TypeDef {
        name: "builtin_interfaces/msg/Time",
        fields: &[f("sec", INT32), f("nanosec", UINT32)],
    },
    TypeDef {
        name: "std_msgs/msg/Header",
        fields: &[n("stamp", "builtin_interfaces/msg/Time"), f("frame_id", STRING)],
    },
    TypeDef {
        name: "std_msgs/msg/String",
        fields: &[f("data", STRING)],
    },
    TypeDef {
        name: "std_msgs/msg/Int8",
        fields: &[f("data", INT8)],
    },
    TypeDef {
        name: "std_msgs/msg/MultiArrayDimension",
        fields: &[f("label", STRING), f("size", UINT32), f("stride", UINT32)],
    },
    TypeDef {
        name: "std_msgs/msg/MultiArrayLayout",
        fields: &[
            seq(n("dim", "std_msgs/msg/MultiArrayDimension")),
            f("data_offset", UINT32),
        ],
    },
    TypeDef {
        name: "std_msgs/msg/Float64MultiArray",
        fields: &[
            n("layout", "std_msgs/msg/MultiArrayLayout"),
            seq(f("data", FLOAT64)),
        ],
    },
    TypeDef {
        name: "geometry_msgs/msg/Vector3",
        fields: &[f("x", FLOAT64), f("y", FLOAT64), f("z", FLOAT64)],
    },
    TypeDef {
        name: "geometry_msgs/msg/Twist",
        fields: &[
            n("linear", "geometry_msgs/msg/Vector3"),
            n("angular", "geometry_msgs/msg/Vector3"),
        ],
    },
    TypeDef {
        name: "geometry_msgs/msg/TwistStamped",
        fields: &[
            n("header", "std_msgs/msg/Header"),
            n("twist", "geometry_msgs/msg/Twist"),
        ],
    },
    TypeDef {
        name: "geometry_msgs/msg/Point",
        fields: &[f("x", FLOAT64), f("y", FLOAT64), f("z", FLOAT64)],
    },
    TypeDef {
        name: "geometry_msgs/msg/Quaternion",
        fields: &[f("x", FLOAT64), f("y", FLOAT64), f("z", FLOAT64), f("w", FLOAT64)],
    },
    TypeDef {
        name: "geometry_msgs/msg/Pose",
        fields: &[
            n("position", "geometry_msgs/msg/Point"),
            n("orientation", "geometry_msgs/msg/Quaternion"),
        ],
    },
    TypeDef {
        name: "geometry_msgs/msg/PoseStamped",
        fields: &[
            n("header", "std_msgs/msg/Header"),
            n("pose", "geometry_msgs/msg/Pose"),
        ],
    },
    TypeDef {
        name: "sensor_msgs/msg/JointState",
        fields: &[
            n("header", "std_msgs/msg/Header"),
            seq(f("name", STRING)),
            seq(f("position", FLOAT64)),
            seq(f("velocity", FLOAT64)),
            seq(f("effort", FLOAT64)),
        ],
    },
    TypeDef {
        name: "control_msgs/msg/JointJog",
        fields: &[
            n("header", "std_msgs/msg/Header"),
            seq(f("joint_names", STRING)),
            seq(f("displacements", FLOAT64)),
            seq(f("velocities", FLOAT64)),
            f("duration", FLOAT64),
        ],
    },
];

/// The definition of a type by its full name.
pub fn type_def(name: &str) -> Option<&'static TypeDef> {
    TYPES.iter().find(|t| t.name == name)
}

fn struct_json(t: &TypeDef, out: &mut String) {
    out.push_str("{\"type_name\": \"");
    out.push_str(t.name);
    out.push_str("\", \"fields\": [");
    for (i, field) in t.fields.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        out.push_str(&format!(
            "{{\"name\": \"{}\", \"type\": {{\"type_id\": {}, \"capacity\": 0, \
             \"string_capacity\": 0, \"nested_type_name\": \"{}\"}}}}",
            field.name, field.type_id, field.nested
        ));
    }
    out.push_str("]}");
}

/// The JSON that is hashed: the type and, sorted by name, every type it refers to.
/// `None` for a type not in [`TYPES`] or one referring to such a type.
pub fn description_json(name: &str) -> Option<String> {
    let root = type_def(name)?;
    let mut referenced: Vec<&TypeDef> = Vec::new();
    let mut todo: Vec<&str> = root.fields.iter().map(|f| f.nested).collect();
    while let Some(nested) = todo.pop() {
        if nested.is_empty() || referenced.iter().any(|t| t.name == nested) {
            continue;
        }
        let t = type_def(nested)?;
        todo.extend(t.fields.iter().map(|f| f.nested));
        referenced.push(t);
    }
    referenced.sort_by_key(|t| t.name);
    let mut out = String::from("{\"type_description\": ");
    struct_json(root, &mut out);
    out.push_str(", \"referenced_type_descriptions\": [");
    for (i, t) in referenced.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        struct_json(t, &mut out);
    }
    out.push_str("]}");
    Some(out)
}

/// `RIHS01_<sha256 hex>` of a type in [`TYPES`].
pub fn rihs01(name: &str) -> Option<String> {
    let digest = Sha256::digest(description_json(name)?.as_bytes());
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    Some(format!("RIHS01_{hex}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hash of `std_msgs/msg/String` as a ROS 2 Jazzy system announces it (the key
    /// `0/chatter/std_msgs::msg::dds_::String_/RIHS01_df66...` in rmw_zenoh's README):
    /// the JSON form and the digest agree with rosidl's, byte for byte. The Python suite
    /// checks every other type against rosbags' implementation.
    #[test]
    fn the_string_type_hashes_as_ros_2_announces_it() {
        assert_eq!(
            rihs01("std_msgs/msg/String").unwrap(),
            "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
    }

    #[test]
    fn every_type_refers_only_to_types_it_defines() {
        for t in TYPES {
            assert!(rihs01(t.name).is_some(), "{}", t.name);
        }
        assert!(rihs01("std_msgs/msg/Bool").is_none());
    }

    #[test]
    fn referenced_types_are_listed_once_and_sorted() {
        let j = description_json("geometry_msgs/msg/TwistStamped").unwrap();
        let names: Vec<usize> = [
            "\"builtin_interfaces/msg/Time\"",
            "\"geometry_msgs/msg/Twist\"",
            "\"geometry_msgs/msg/Vector3\"",
            "\"std_msgs/msg/Header\"",
        ]
        .iter()
        .map(|n| j.rfind(&format!("\"type_name\": {n}")).unwrap())
        .collect();
        assert!(names.is_sorted(), "{j}");
        assert_eq!(
            j.matches("\"type_name\": \"geometry_msgs/msg/Vector3\"").count(),
            1
        );
    }
}
