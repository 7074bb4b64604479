//! How `rmw_zenoh` (ROS 2's Zenoh middleware, tier 1 since Jazzy) maps ROS 2 onto Zenoh,
//! as its design document and sources define it: the names, keys, tokens and
//! attachments a participant must use for `ros2 topic list`, `ros2 node list` and every
//! ROS 2 subscriber and publisher to see it. Pure strings and bytes; the session is the
//! bridge's (`bridge::ros2`).
//!
//! - Data: a topic `/a/b` of type `pkg/msg/T` in domain `d` is the key
//!   `d/a/b/pkg::msg::dds_::T_/RIHS01_<hash>`; the payload is the CDR message with its
//!   encapsulation header.
//! - Each sample carries an attachment: the publisher's sequence number (i64), the source
//!   time (i64 ns since the Unix epoch) and the publisher's GID (16 bytes), in Zenoh's
//!   serialization (little-endian integers, a sequence as a LEB128 count and elements).
//! - Discovery: a liveliness token per node and per endpoint,
//!   `@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS>/<enclave>/<namespace>/<node>`
//!   and, for an endpoint, `/<topic>/<type>/<hash>/<qos>`, every `/` inside a name
//!   written `%`. An endpoint's GID is the XXH3-128 of its token.

use super::msgs::dds_type_name;
use super::typehash::rihs01;

/// The liveliness tokens' admin space.
pub const ADMIN_SPACE: &str = "@ros2_lv";

/// The kind of entity a token announces.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EntityKind {
    Node,
    Publisher,
    Subscription,
}

impl EntityKind {
    pub const fn code(self) -> &'static str {
        match self {
            Self::Node => "NN",
            Self::Publisher => "MP",
            Self::Subscription => "MS",
        }
    }
}

/// A name with every `/` written `%` (a name is one chunk of a key).
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// Whether `name` is a valid ROS 2 name token sequence: `/`-separated tokens of letters,
/// digits and `_`, none empty, none starting with a digit.
fn valid_tokens(name: &str) -> bool {
    name.split('/').all(|t| {
        !t.is_empty()
            && !t.starts_with(|c: char| c.is_ascii_digit())
            && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
    })
}

/// A node's namespace, normalised: `/` or `/a/b` (a missing leading `/` is added).
pub fn namespace(ns: &str) -> Result<String, String> {
    let ns = format!("/{}", ns.trim_start_matches('/'));
    let inner = ns.trim_end_matches('/');
    if inner.is_empty() {
        return Ok("/".into());
    }
    if !valid_tokens(&inner[1..]) {
        return Err(format!(
            "{ns:?} is not a ROS 2 namespace (tokens of letters, digits and _)"
        ));
    }
    Ok(inner.to_string())
}

/// A node name: one token.
pub fn node_name(name: &str) -> Result<String, String> {
    if name.contains('/') || !valid_tokens(name) {
        return Err(format!(
            "{name:?} is not a ROS 2 node name (letters, digits and _)"
        ));
    }
    Ok(name.to_string())
}

/// A topic's fully qualified name, as rcl expands it: `~/x` is under the node
/// (`/ns/node/x`), `x` under the namespace (`/ns/x`), `/x` is absolute.
pub fn resolve(topic: &str, ns: &str, node: &str) -> Result<String, String> {
    let base = if ns == "/" { "" } else { ns };
    let full = if let Some(rest) = topic.strip_prefix("~/") {
        format!("{base}/{node}/{rest}")
    } else if topic.starts_with('/') {
        topic.to_string()
    } else {
        format!("{base}/{topic}")
    };
    if !valid_tokens(&full[1..]) {
        return Err(format!(
            "{topic:?} is not a ROS 2 topic name (tokens of letters, digits and _)"
        ));
    }
    Ok(full)
}

/// The data key of a topic (`full` from [`resolve`]) of a type known to
/// [`super::typehash`].
pub fn topic_key(domain: u32, full: &str, type_name: &str) -> Option<String> {
    Some(format!(
        "{domain}/{}/{}/{}",
        full.trim_matches('/'),
        dds_type_name(type_name),
        rihs01(type_name)?
    ))
}

/// An endpoint's QoS in a token, as rmw_zenoh writes it: each policy empty where it is
/// rmw_zenoh's default (reliable, volatile, keep last, infinite deadline, lifespan and
/// lease, automatic liveliness), the depth always given (rclcpp's default is 10, not
/// rmw_zenoh's 42). `reliable: false` is best effort (`2`).
pub fn qos(reliable: bool, depth: u32) -> String {
    let reliability = if reliable { "" } else { "2" };
    let depth = if depth == 42 {
        String::new()
    } else {
        depth.to_string()
    };
    format!("{reliability}::,{depth}:,:,:,,")
}

/// What a token says of the node it belongs to.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NodeInfo {
    pub domain: u32,
    /// The Zenoh session's id, as Zenoh prints it (lowercase hex).
    pub zid: String,
    pub node_id: u32,
    pub namespace: String,
    pub name: String,
}

/// An endpoint: its topic's full name, type, and QoS string ([`qos`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Endpoint<'a> {
    pub topic: &'a str,
    pub type_name: &'a str,
    pub qos: &'a str,
}

/// The liveliness token of a node (`endpoint` None, `kind` Node) or of one of its
/// endpoints. The enclave is the default one, `/`.
pub fn token(
    n: &NodeInfo,
    entity_id: u32,
    kind: EntityKind,
    endpoint: Option<&Endpoint<'_>>,
) -> Option<String> {
    let mut t = format!(
        "{ADMIN_SPACE}/{}/{}/{}/{entity_id}/{}/%/{}/{}",
        n.domain,
        n.zid,
        n.node_id,
        kind.code(),
        mangle(&n.namespace),
        mangle(&n.name)
    );
    if let Some(e) = endpoint {
        t.push_str(&format!(
            "/{}/{}/{}/{}",
            mangle(e.topic),
            dds_type_name(e.type_name),
            rihs01(e.type_name)?,
            e.qos
        ));
    }
    Some(t)
}

/// An entity's GID: XXH3-128 of its token, the low 64 bits first, each little-endian.
pub fn gid(token: &str) -> [u8; 16] {
    let h = xxhash_rust::xxh3::xxh3_128(token.as_bytes());
    let mut g = [0u8; 16];
    g[..8].copy_from_slice(&(h as u64).to_le_bytes());
    g[8..].copy_from_slice(&((h >> 64) as u64).to_le_bytes());
    g
}

/// A sample's attachment: sequence number, source time (ns since the Unix epoch), GID.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Attachment {
    pub sequence_number: i64,
    pub source_timestamp: i64,
    pub gid: [u8; 16],
}

/// The attachment's size: two i64, the GID's count (one LEB128 byte: 16) and 16 bytes.
pub const ATTACHMENT_LEN: usize = 33;

impl Attachment {
    pub fn to_bytes(&self) -> [u8; ATTACHMENT_LEN] {
        let mut b = [0u8; ATTACHMENT_LEN];
        b[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        b[8..16].copy_from_slice(&self.source_timestamp.to_le_bytes());
        b[16] = 16;
        b[17..].copy_from_slice(&self.gid);
        b
    }

    /// The attachment of a received sample: exactly [`ATTACHMENT_LEN`] bytes with a GID
    /// count of 16, or rmw_zenoh's earlier form, each value behind its name (what Jazzy's
    /// rmw_zenoh_cpp up to 0.2.3 sends); otherwise `None`.
    pub fn parse(b: &[u8]) -> Option<Self> {
        if b.len() == ATTACHMENT_LEN && b[16] == 16 {
            return Some(Self {
                sequence_number: i64::from_le_bytes(b[..8].try_into().ok()?),
                source_timestamp: i64::from_le_bytes(b[8..16].try_into().ok()?),
                gid: b[17..].try_into().ok()?,
            });
        }
        Self::parse_named(b)
    }

    /// `"sequence_number"`, i64, `"source_timestamp"`, i64, `"source_gid"`, the GID: each
    /// name a LEB128 length (one byte here) and its bytes.
    fn parse_named(b: &[u8]) -> Option<Self> {
        fn name<'a>(b: &'a [u8], n: &str) -> Option<&'a [u8]> {
            let (len, tail) = b.split_first()?;
            (*len as usize == n.len()).then_some(())?;
            tail.strip_prefix(n.as_bytes())
        }
        let (seq, rest) = name(b, "sequence_number")?.split_first_chunk::<8>()?;
        let (ts, rest) = name(rest, "source_timestamp")?.split_first_chunk::<8>()?;
        match name(rest, "source_gid")? {
            [16, gid @ ..] if gid.len() == 16 => Some(Self {
                sequence_number: i64::from_le_bytes(*seq),
                source_timestamp: i64::from_le_bytes(*ts),
                gid: gid.try_into().ok()?,
            }),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The key of rmw_zenoh's README example, `ros2 run demo_nodes_cpp talker`.
    #[test]
    fn a_topic_key_is_domain_name_type_and_hash() {
        assert_eq!(
            topic_key(0, "/chatter", "std_msgs/msg/String").unwrap(),
            "0/chatter/std_msgs::msg::dds_::String_/\
             RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
    }

    #[test]
    fn names_resolve_as_rcl_expands_them() {
        assert_eq!(
            resolve("~/delta_twist_cmds", "/", "servoloop").unwrap(),
            "/servoloop/delta_twist_cmds"
        );
        assert_eq!(
            resolve("~/status", "/cell1", "servoloop").unwrap(),
            "/cell1/servoloop/status"
        );
        assert_eq!(
            resolve("joint_states", "/cell1", "n").unwrap(),
            "/cell1/joint_states"
        );
        assert_eq!(resolve("/joint_states", "/cell1", "n").unwrap(), "/joint_states");
        for bad in ["/a//b", "/a/", "/1a", "/a b", "~x"] {
            assert!(resolve(bad, "/", "n").is_err(), "{bad}");
        }
        assert_eq!(namespace("").unwrap(), "/");
        assert_eq!(namespace("cell1/").unwrap(), "/cell1");
        assert!(namespace("/a/-").is_err());
        assert!(node_name("a/b").is_err());
    }

    #[test]
    fn tokens_mangle_names_and_carry_the_endpoint() {
        let n = NodeInfo {
            domain: 0,
            zid: "a1b2".into(),
            node_id: 0,
            namespace: "/".into(),
            name: "servoloop".into(),
        };
        assert_eq!(
            token(&n, 0, EntityKind::Node, None).unwrap(),
            "@ros2_lv/0/a1b2/0/0/NN/%/%/servoloop"
        );
        let q = qos(true, 10);
        let e = Endpoint {
            topic: "/servoloop/status",
            type_name: "std_msgs/msg/Int8",
            qos: &q,
        };
        let t = token(&n, 3, EntityKind::Publisher, Some(&e)).unwrap();
        assert!(
            t.starts_with(
                "@ros2_lv/0/a1b2/0/3/MP/%/%/servoloop/%servoloop%status/std_msgs::msg::dds_::Int8_/RIHS01_"
            ),
            "{t}"
        );
        assert!(t.ends_with("/::,10:,:,:,,"), "{t}");
        assert_eq!(qos(false, 42), "2::,:,:,:,,");
    }

    /// The attachment as zenoh-cpp's serializer writes rmw_zenoh's (int64, int64,
    /// std::array<uint8_t, 16> with its count); anything else is refused.
    #[test]
    fn the_attachment_is_33_bytes_and_anything_else_is_refused() {
        let a = Attachment {
            sequence_number: 7,
            source_timestamp: -1,
            gid: [9; 16],
        };
        let b = a.to_bytes();
        assert_eq!(&b[..8], &7i64.to_le_bytes());
        assert_eq!(&b[8..16], &[0xff; 8]);
        assert_eq!(b[16], 16);
        assert_eq!(Attachment::parse(&b), Some(a));
        assert_eq!(Attachment::parse(&b[..32]), None);
        let mut bad = b;
        bad[16] = 15;
        assert_eq!(Attachment::parse(&bad), None);
        // The earlier form, names before values (rmw_zenoh_cpp <= 0.2.3).
        let mut named = Vec::new();
        for (n, v) in [("sequence_number", 7i64), ("source_timestamp", -1)] {
            named.push(n.len() as u8);
            named.extend(n.as_bytes());
            named.extend(v.to_le_bytes());
        }
        named.push(10);
        named.extend(b"source_gid");
        named.push(16);
        named.extend([9; 16]);
        assert_eq!(Attachment::parse(&named), Some(a));
        assert_eq!(Attachment::parse(&named[..named.len() - 1]), None);
        named[1] = b'S';
        assert_eq!(Attachment::parse(&named), None);
    }

    /// XXH3-128 as the reference implementation computes it (the values are those of
    /// the `xxhash` Python package, which wraps it): the GIDs rmw_zenoh computes.
    #[test]
    fn gids_are_xxh3_128_of_the_token() {
        let as_u128 = |g: [u8; 16]| {
            (u128::from(u64::from_le_bytes(g[8..].try_into().unwrap())) << 64)
                | u128::from(u64::from_le_bytes(g[..8].try_into().unwrap()))
        };
        assert_eq!(as_u128(gid("")), 0x99aa06d3014798d86001c324468d497f);
        assert_eq!(
            as_u128(gid("@ros2_lv/0/a1b2/0/0/NN/%/%/servoloop")),
            0x46a49e58df1f0d870b2fed885962a836
        );
    }
}
