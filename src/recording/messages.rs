//! The CDR of each message of a recording (the channels and their schemas are in
//! [`super::schemas`]): a tick record into its messages, and `/servoloop/tick` and
//! `/servoloop/obstacles` back into records for `replay`.

use super::{HAS_JOG, HAS_JOINT_STATE, HAS_POSE, HAS_TWIST, TableRecord, TickRecord};
use crate::contract::MAX_OBSTACLE_ENTRIES;
use crate::contract::{
    FRAME_TOOL, JointJogCommand, JointRates, JointState, MAX_JOINTS, ObstacleEntry, ObstacleTable,
    PoseCommand, TwistCommand,
};
use crate::ros2::cdr::{CdrError, CdrReader, CdrWriter};

pub use super::schemas::*;

/// Encodes the messages of one tick record; its buffers are reused (no allocation per
/// message once they have grown to the largest one).
pub struct Encoder {
    joint_names: Vec<String>,
    dof: usize,
    buf: Vec<u8>,
}

/// One encoded message: its channel index, log time and publish time (ns); the bytes are
/// in the encoder's buffer until the next call.
pub struct Encoded {
    pub channel: usize,
    pub log_time: u64,
    pub publish_time: u64,
}

impl Encoder {
    pub fn new(joint_names: &[String]) -> Self {
        Self {
            joint_names: joint_names.to_vec(),
            dof: joint_names.len().min(MAX_JOINTS),
            buf: Vec::with_capacity(4096),
        }
    }

    pub fn bytes(&self) -> &[u8] {
        &self.buf
    }

    /// Every message of `r`, each handed to `sink` with its bytes.
    pub fn each<E>(
        &mut self,
        r: &TickRecord,
        mut sink: impl FnMut(&Encoded, &[u8]) -> Result<(), E>,
    ) -> Result<(), E> {
        let log = r.sent_ns;
        let n = self.dof;
        if r.present & HAS_JOINT_STATE != 0 {
            let js = &r.joint_state;
            let mut w = CdrWriter::start(&mut self.buf);
            w.header(js.stamp_ns, "");
            w.string_seq(self.joint_names.iter().map(String::as_str));
            w.f64_seq(&js.position[..n]);
            w.f64_seq(&js.velocity[..n]);
            w.f64_seq(&[]);
            sink(&at(JOINT_STATES, log, js.stamp_ns), &self.buf)?;
        }
        if r.present & HAS_TWIST != 0 {
            let t = &r.twist;
            let mut w = CdrWriter::start(&mut self.buf);
            w.header(t.stamp_ns, if t.frame == FRAME_TOOL { "tool" } else { "base" });
            w.f64_array(&t.linear);
            w.f64_array(&t.angular);
            sink(&at(TWIST, log, t.stamp_ns), &self.buf)?;
        }
        if r.present & HAS_JOG != 0 {
            let j = &r.jog;
            let mut w = CdrWriter::start(&mut self.buf);
            w.header(j.stamp_ns, "");
            w.string_seq(self.joint_names.iter().map(String::as_str));
            w.f64_seq(&[]);
            w.f64_seq(&j.velocity[..n]);
            w.f64(0.0);
            sink(&at(JOG, log, j.stamp_ns), &self.buf)?;
        }
        if r.present & HAS_POSE != 0 {
            let p = &r.pose;
            let mut w = CdrWriter::start(&mut self.buf);
            w.header(p.stamp_ns, "base");
            w.f64_array(&p.position);
            w.f64_array(&p.orientation);
            sink(&at(POSE, log, p.stamp_ns), &self.buf)?;
        }
        let rates = &r.rates;
        let mut w = CdrWriter::start(&mut self.buf);
        w.header(rates.stamp_ns, "");
        w.string_seq(self.joint_names.iter().map(String::as_str));
        w.f64_seq(&[]);
        w.f64_seq(&rates.velocity[..n]);
        w.f64_seq(&[]);
        sink(&at(RATES, log, rates.stamp_ns), &self.buf)?;

        let mut w = CdrWriter::start(&mut self.buf);
        w.u64(r.tick);
        w.u32(rates.status);
        w.u32(rates.flags);
        w.f64(rates.sigma_min);
        w.f64(rates.damping);
        w.f64(rates.scale);
        w.u64(rates.joint_state_seq);
        w.u64(rates.command_seq);
        w.u64(r.dropped_before);
        sink(&at(STATUS, log, rates.stamp_ns), &self.buf)?;

        let mut w = CdrWriter::start(&mut self.buf);
        w.u64(r.tick);
        w.u64(r.wake_ns);
        w.u64(r.input_ns);
        w.u64(r.output_ns);
        w.u64(r.sent_ns);
        w.f64(r.output_ns.saturating_sub(r.input_ns) as f64 * 1e-3);
        w.f64(r.sent_ns.saturating_sub(r.wake_ns) as f64 * 1e-3);
        sink(&at(TIMINGS, log, r.wake_ns), &self.buf)?;

        encode_tick(r, &mut self.buf);
        sink(&at(TICK, log, r.wake_ns), &self.buf)
    }

    /// An obstacle table's message (logged at the tick's wake-up, `wake_ns`).
    pub fn table(&mut self, t: &TableRecord, wake_ns: u64) -> Encoded {
        let mut w = CdrWriter::start(&mut self.buf);
        w.u64(t.tick);
        w.u64(t.table.seq);
        w.u64(t.table.stamp_ns);
        w.u32(t.table.count);
        w.u32(t.table.reserved);
        for e in &t.table.entries {
            w.u32(e.kind);
            w.u32(e.enabled);
            w.u32(e.id);
            w.u32(e.reserved);
            w.f64_array(&e.params);
            w.f64(e.influence_distance);
            w.f64(e.security_distance);
        }
        at(OBSTACLES, wake_ns, t.table.stamp_ns)
    }
}

fn at(channel: usize, log_time: u64, publish_time: u64) -> Encoded {
    Encoded {
        channel,
        log_time,
        publish_time,
    }
}

/// `/servoloop/tick`'s CDR of `r`.
pub fn encode_tick(r: &TickRecord, buf: &mut Vec<u8>) {
    let mut w = CdrWriter::start(buf);
    w.u64(r.tick);
    w.u64(r.wake_ns);
    w.u64(r.input_ns);
    w.u64(r.output_ns);
    w.u64(r.sent_ns);
    w.u32(r.present);
    w.u32(r.foreign);
    w.u64(r.dropped_before);
    let js = &r.joint_state;
    w.u64(js.seq);
    w.u64(js.stamp_ns);
    w.u32(js.dof);
    w.u32(js.reserved);
    w.f64_array(&js.position);
    w.f64_array(&js.velocity);
    let t = &r.twist;
    w.u64(t.seq);
    w.u64(t.stamp_ns);
    w.u32(t.frame);
    w.u32(t.reserved);
    w.f64_array(&t.linear);
    w.f64_array(&t.angular);
    let j = &r.jog;
    w.u64(j.seq);
    w.u64(j.stamp_ns);
    w.u32(j.dof);
    w.u32(j.reserved);
    w.f64_array(&j.velocity);
    let p = &r.pose;
    w.u64(p.seq);
    w.u64(p.stamp_ns);
    w.u32(p.frame);
    w.u32(p.reserved);
    w.f64_array(&p.position);
    w.f64_array(&p.orientation);
    encode_rates(&mut w, &r.rates);
}

fn encode_rates(w: &mut CdrWriter<'_>, m: &JointRates) {
    w.u64(m.seq);
    w.u64(m.stamp_ns);
    w.u64(m.joint_state_seq);
    w.u64(m.joint_state_stamp_ns);
    w.u64(m.command_seq);
    w.u32(m.dof);
    w.u32(m.status);
    w.u32(m.flags);
    w.u32(m.reserved);
    w.f64_array(&m.velocity);
    w.f64(m.sigma_min);
    w.f64(m.damping);
    w.f64(m.scale);
}

/// A `/servoloop/tick` message back into its record.
pub fn decode_tick(data: &[u8]) -> Result<TickRecord, CdrError> {
    let mut r = CdrReader::new(data)?;
    let mut t = TickRecord {
        tick: r.u64()?,
        wake_ns: r.u64()?,
        input_ns: r.u64()?,
        output_ns: r.u64()?,
        sent_ns: r.u64()?,
        present: r.u32()?,
        foreign: r.u32()?,
        dropped_before: r.u64()?,
        ..TickRecord::default()
    };
    let mut js = JointState {
        seq: r.u64()?,
        stamp_ns: r.u64()?,
        dof: r.u32()?,
        reserved: r.u32()?,
        ..JointState::default()
    };
    r.f64_array(&mut js.position)?;
    r.f64_array(&mut js.velocity)?;
    t.joint_state = js;
    let mut tw = TwistCommand {
        seq: r.u64()?,
        stamp_ns: r.u64()?,
        frame: r.u32()?,
        reserved: r.u32()?,
        ..TwistCommand::default()
    };
    r.f64_array(&mut tw.linear)?;
    r.f64_array(&mut tw.angular)?;
    t.twist = tw;
    let mut jog = JointJogCommand {
        seq: r.u64()?,
        stamp_ns: r.u64()?,
        dof: r.u32()?,
        reserved: r.u32()?,
        ..JointJogCommand::default()
    };
    r.f64_array(&mut jog.velocity)?;
    t.jog = jog;
    let mut pose = PoseCommand {
        seq: r.u64()?,
        stamp_ns: r.u64()?,
        frame: r.u32()?,
        reserved: r.u32()?,
        ..PoseCommand::default()
    };
    r.f64_array(&mut pose.position)?;
    r.f64_array(&mut pose.orientation)?;
    t.pose = pose;
    t.rates = decode_rates(&mut r)?;
    Ok(t)
}

fn decode_rates(r: &mut CdrReader<'_>) -> Result<JointRates, CdrError> {
    let mut m = JointRates {
        seq: r.u64()?,
        stamp_ns: r.u64()?,
        joint_state_seq: r.u64()?,
        joint_state_stamp_ns: r.u64()?,
        command_seq: r.u64()?,
        dof: r.u32()?,
        status: r.u32()?,
        flags: r.u32()?,
        reserved: r.u32()?,
        ..JointRates::default()
    };
    r.f64_array(&mut m.velocity)?;
    m.sigma_min = r.f64()?;
    m.damping = r.f64()?;
    m.scale = r.f64()?;
    Ok(m)
}

/// A `/servoloop/obstacles` message back into its record.
pub fn decode_table(data: &[u8]) -> Result<TableRecord, CdrError> {
    let mut r = CdrReader::new(data)?;
    let tick = r.u64()?;
    let mut table = ObstacleTable {
        seq: r.u64()?,
        stamp_ns: r.u64()?,
        count: r.u32()?,
        reserved: r.u32()?,
        ..ObstacleTable::default()
    };
    for e in table.entries.iter_mut().take(MAX_OBSTACLE_ENTRIES) {
        let mut entry = ObstacleEntry {
            kind: r.u32()?,
            enabled: r.u32()?,
            id: r.u32()?,
            reserved: r.u32()?,
            ..ObstacleEntry::default()
        };
        r.f64_array(&mut entry.params)?;
        entry.influence_distance = r.f64()?;
        entry.security_distance = r.f64()?;
        *e = entry;
    }
    Ok(TableRecord { tick, table })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record() -> TickRecord {
        let mut r = TickRecord {
            tick: 42,
            wake_ns: 1_000,
            input_ns: 1_200,
            output_ns: 3_500,
            sent_ns: 4_000,
            present: HAS_JOINT_STATE | HAS_TWIST | HAS_POSE,
            foreign: 2,
            dropped_before: 3,
            ..TickRecord::default()
        };
        r.joint_state.seq = 7;
        r.joint_state.position[5] = -0.125;
        r.joint_state.velocity[7] = f64::MIN_POSITIVE;
        r.twist.linear = [0.1, -0.2, 1e-300];
        r.twist.frame = FRAME_TOOL;
        r.jog.velocity[0] = 3.0;
        r.pose.orientation = [0.0, 0.0, 0.0, 1.0];
        r.rates.velocity[3] = std::f64::consts::PI;
        r.rates.status = 11;
        r.rates.sigma_min = -1.0;
        r
    }

    #[test]
    fn a_tick_record_survives_its_encoding_bit_for_bit() {
        let r = record();
        let mut buf = Vec::new();
        encode_tick(&r, &mut buf);
        let back = decode_tick(&buf).unwrap();
        assert_eq!(back, r);
        // Every field on the wire, nothing more: the header and 8-byte-aligned fields.
        assert!(decode_tick(&buf[..buf.len() - 1]).is_err());
    }

    #[test]
    fn an_obstacle_table_survives_its_encoding() {
        let mut t = TableRecord {
            tick: 9,
            ..TableRecord::default()
        };
        t.table.seq = 3;
        t.table.count = 1;
        t.table.entries[0] = ObstacleEntry::sphere(5, [0.5, 0.0, 0.4], 0.1);
        let mut e = Encoder::new(&["a".to_string()]);
        let enc = e.table(&t, 77);
        assert_eq!((enc.channel, enc.log_time), (OBSTACLES, 77));
        assert_eq!(decode_table(e.bytes()).unwrap(), t);
    }

    #[test]
    fn every_tick_writes_rates_status_timings_and_the_tick_and_the_inputs_that_came() {
        let mut e = Encoder::new(&["j1".into(), "j2".into()]);
        let mut seen = Vec::new();
        e.each::<()>(&record(), |m, _| {
            seen.push(m.channel);
            Ok(())
        })
        .unwrap();
        assert_eq!(seen, [JOINT_STATES, TWIST, POSE, RATES, STATUS, TIMINGS, TICK]);
    }
}
