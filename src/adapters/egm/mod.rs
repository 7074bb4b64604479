//! `servoloop egm` (feature `egm`): the sensor side of ABB Externally Guided Motion in
//! joint mode, as a client of the contract like any controller co-process
//! (docs/interfaces.md). Each `EgmRobot` from the controller becomes a joint state; the
//! daemon's answer to that very sample becomes the `EgmSensor` reply: the speed reference
//! (deg/s) and the position reference one cycle ahead along it (deg), so the robot's
//! position correction and its speed feed-forward agree. No answer in time: zero speed at
//! the measured position, never a held velocity.
//!
//! This module is the wire format without sockets (the translation, pure, as a
//! [`Protocol`]); the UDP loop is `adapters::udp`, shared with RSI;
//! `tools::emulate::egm` is the robot side for tests and demos.

pub mod wire;

pub use crate::adapters::{MessageReject, Protocol, Sample};
pub use crate::config::{AxisMap, JointMap};
use crate::contract::{JointRates, MAX_JOINTS};
use wire::{EgmHeader, EgmJoints, EgmPlanned, EgmRobot, EgmSensor, EgmSpeedRef, MessageType};

/// EGM in joint mode, as the adapter speaks it.
#[derive(Clone, Debug, PartialEq)]
pub struct Egm {
    pub map: JointMap,
    /// The EGM cycle (s): how far ahead the position reference is put.
    pub cycle_s: f64,
}

impl Egm {
    /// The configuration's `[egm]` map at `cycle_s`.
    pub fn new(config: &crate::config::Config, cycle_s: f64) -> Self {
        Self {
            map: config.egm().clone(),
            cycle_s,
        }
    }
}

impl Protocol for Egm {
    fn read(&self, bytes: &[u8]) -> Result<Sample, MessageReject> {
        read_robot(bytes, &self.map)
    }
    fn follows(&self, prev: u64, next: u64) -> bool {
        next == (prev + 1) & u64::from(u32::MAX)
    }
    fn reply(&self, s: &Sample, answer: Option<&JointRates>, out: &mut Vec<u8>) {
        out.clear();
        prost::Message::encode(&reply(s, answer, &self.map, self.cycle_s), out).expect("a Vec grows");
    }
    fn dof(&self) -> usize {
        self.map.dof()
    }
}

/// Reads one datagram: `EgmRobot` with a header seqno and feedback joints.
pub fn read_robot(bytes: &[u8], map: &JointMap) -> Result<Sample, MessageReject> {
    let m: EgmRobot = prost::Message::decode(bytes).map_err(|_| MessageReject::Decode)?;
    let header = m.header.as_ref().ok_or(MessageReject::Missing)?;
    let seqno = header.seqno.ok_or(MessageReject::Missing)?;
    let joints = m
        .feed_back
        .as_ref()
        .and_then(|f| f.joints.as_ref())
        .ok_or(MessageReject::Missing)?;
    // No robot sends more axes than a chain can have; the reply carries as many as came,
    // so a longer message would make the adapter an amplifier toward its sender.
    if joints.joints.len() > MAX_JOINTS {
        return Err(MessageReject::Joints);
    }
    let q = map.to_chain(&joints.joints).ok_or(MessageReject::Joints)?;
    Ok(Sample {
        id: u64::from(seqno),
        tm: u64::from(header.tm.unwrap_or(0)),
        q,
        axes: joints.joints.len(),
    })
}

/// The reply to sample `s`: with the daemon's answer, its rates (deg/s) and the position
/// one `cycle_s` along them (deg); without one, zero speed at the measured position.
pub fn reply(s: &Sample, answer: Option<&JointRates>, map: &JointMap, cycle_s: f64) -> EgmSensor {
    let dof = map.dof();
    let qdot: [f64; MAX_JOINTS] = answer.map_or([0.0; MAX_JOINTS], |r| r.velocity);
    let mut target = s.q;
    for i in 0..dof {
        target[i] += qdot[i] * cycle_s;
    }
    EgmSensor {
        header: Some(EgmHeader {
            seqno: Some(s.id as u32),
            tm: Some(s.tm as u32),
            mtype: Some(MessageType::Correction as i32),
        }),
        planned: Some(EgmPlanned {
            joints: Some(EgmJoints {
                joints: map.to_axis_degrees(&target[..dof], s.axes),
            }),
            ..Default::default()
        }),
        speed_ref: Some(EgmSpeedRef {
            joints: Some(EgmJoints {
                joints: map.to_axis_speeds(&qdot[..dof], s.axes),
            }),
            ..Default::default()
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    fn robot(seqno: u32, joints: Vec<f64>) -> Vec<u8> {
        EgmRobot {
            header: Some(EgmHeader {
                seqno: Some(seqno),
                tm: Some(77),
                mtype: Some(MessageType::Data as i32),
            }),
            feed_back: Some(wire::EgmFeedBack {
                joints: Some(EgmJoints { joints }),
                ..Default::default()
            }),
            ..Default::default()
        }
        .encode_to_vec()
    }

    /// A message with more axes than a chain can have is refused, not answered with a
    /// reply as long (24 kB in would be 54 kB out toward whoever the sender claims to be).
    #[test]
    fn a_message_with_more_axes_than_a_chain_can_have_is_refused() {
        let map = JointMap::identity(6);
        assert_eq!(
            read_robot(&robot(1, vec![0.0; 3000]), &map),
            Err(MessageReject::Joints)
        );
        let s = read_robot(&robot(1, vec![0.0; MAX_JOINTS]), &map).unwrap();
        let r = reply(&s, None, &map, 0.004);
        assert_eq!(r.speed_ref.unwrap().joints.unwrap().joints.len(), MAX_JOINTS);
    }

    /// The unit checks: 1 rad/s appears as 57.2958 deg/s in speedRef, and the
    /// position reference moves by rate x cycle, in degrees (to 1e-9).
    #[test]
    fn a_rate_of_one_radian_per_second_is_57_2958_degrees_per_second() {
        let map = JointMap::identity(6);
        let s = read_robot(&robot(5, vec![10.0, 0.0, 0.0, 0.0, 0.0, 0.0]), &map).unwrap();
        assert!((s.q[0] - 10f64.to_radians()).abs() < 1e-15);
        let rates = JointRates {
            velocity: [1.0, -0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        let r = reply(&s, Some(&rates), &map, 0.004);
        let speed = &r.speed_ref.unwrap().joints.unwrap().joints;
        assert!((speed[0] - 57.29577951308232).abs() < 1e-9, "{speed:?}");
        assert!((speed[1] + 28.64788975654116).abs() < 1e-9);
        let pos = &r.planned.unwrap().joints.unwrap().joints;
        assert!(
            (pos[0] - (10.0 + 57.29577951308232 * 0.004)).abs() < 1e-9,
            "{pos:?}"
        );
        assert_eq!(r.header.unwrap().seqno, Some(5));
    }

    #[test]
    fn without_an_answer_the_reply_is_zero_speed_at_the_measured_position() {
        let map = JointMap::identity(6);
        let s = read_robot(&robot(1, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), &map).unwrap();
        let r = reply(&s, None, &map, 0.004);
        assert_eq!(r.speed_ref.unwrap().joints.unwrap().joints, vec![0.0; 6]);
        let pos = r.planned.unwrap().joints.unwrap().joints;
        for (p, want) in pos.iter().zip([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]) {
            assert!((p - want).abs() < 1e-12);
        }
    }

    #[test]
    fn the_map_applies_sign_and_offset_both_ways() {
        let mut map = JointMap::identity(2);
        map.joints[0] = AxisMap {
            axis: 1,
            sign: -1.0,
            offset: 0.5,
        };
        map.joints[1].axis = 0;
        let q = map.to_chain(&[90.0, 45.0]).unwrap();
        assert!((q[0] - (-45f64.to_radians() + 0.5)).abs() < 1e-15);
        assert!((q[1] - 90f64.to_radians()).abs() < 1e-15);
        let back = map.to_axis_degrees(&q[..2], 2);
        assert!(
            (back[0] - 90.0).abs() < 1e-12 && (back[1] - 45.0).abs() < 1e-12,
            "{back:?}"
        );
        assert_eq!(map.to_axis_speeds(&[1.0, 0.0], 2)[1], -57.29577951308232);
    }

    #[test]
    fn garbage_short_and_non_finite_messages_are_refused() {
        let map = JointMap::identity(6);
        assert_eq!(read_robot(&[0xff, 0xff, 0xff], &map), Err(MessageReject::Decode));
        assert_eq!(read_robot(&[], &map), Err(MessageReject::Missing));
        assert_eq!(
            read_robot(&robot(1, vec![0.0; 5]), &map),
            Err(MessageReject::Joints)
        );
        assert_eq!(
            read_robot(&robot(1, vec![0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0]), &map),
            Err(MessageReject::Joints)
        );
        let full = robot(1, vec![0.0; 6]);
        for n in 0..full.len() {
            // A truncated message never reads as a whole one.
            if let Ok(s) = read_robot(&full[..n], &map) {
                panic!("{n} bytes read as {s:?}");
            }
        }
    }
}
