//! ROS 2 on the wire, without ROS: CDR ([`cdr`]), the messages servoloop reads and writes
//! ([`msgs`]), their RIHS01 type hashes ([`typehash`]), and rmw_zenoh's names, keys,
//! discovery tokens and attachments ([`rmw_zenoh`]). Pure data and bytes, no I/O: the
//! recorder writes its MCAP channels with it, the bridge (`bridge --ros2`) its topics.
//!
//! **Invariant:** what these modules write is what a ROS 2 Jazzy participant writes, byte
//! for byte; the Python suite holds them to rosbags, an independent implementation.

pub mod cdr;
pub mod msgs;
pub mod rmw_zenoh;
pub mod typehash;
