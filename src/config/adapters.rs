//! `[egm]` and `[rsi]`: how the robot controller's axes map onto the model's joints, for
//! the EGM and RSI adapters (`servoloop egm`, `servoloop rsi`): `q = sign * rad(axis) +
//! offset`. The controller's joint zero and direction are usually the model's (the
//! default, identity map), but a URDF from another source may count a joint the other
//! way or from another zero. `[rsi]` also names the XML elements as the robot's RSI
//! configuration does, and bounds the correction per cycle.

use super::ranges::{finite, positive};
use super::raw::{RawEgm, RawRsi};
use super::validate::Invalid;
use crate::kinematics::MAX_DOF;

/// How one controller axis maps onto a chain joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisMap {
    /// The index of the axis in EGM's `joints` or RSI's A1..A6 (0-based; the TOML counts from 1).
    pub axis: usize,
    /// +1 or -1.
    pub sign: f64,
    /// rad: the model's position where the robot's axis reads 0.
    pub offset: f64,
}

/// The chain's joints, each from a controller axis, in joint order.
#[derive(Clone, Debug, PartialEq)]
pub struct JointMap {
    pub joints: Vec<AxisMap>,
}

impl JointMap {
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The EGM axes' count the map needs (the highest axis used, plus one).
    pub fn axes(&self) -> usize {
        self.joints.iter().map(|j| j.axis + 1).max().unwrap_or(0)
    }

    /// Chain positions (rad) from the controller's axes (deg); `None` if an axis is missing or a
    /// value is not finite.
    pub fn to_chain(&self, egm_deg: &[f64]) -> Option<[f64; MAX_DOF]> {
        let mut q = [0.0; MAX_DOF];
        for (i, m) in self.joints.iter().enumerate() {
            let v = *egm_deg.get(m.axis)?;
            if !v.is_finite() {
                return None;
            }
            q[i] = m.sign * v.to_radians() + m.offset;
        }
        Some(q)
    }

    /// Controller axes (deg) from chain positions (rad), at least `axes` long (axes no joint
    /// maps to: 0).
    pub fn to_axis_degrees(&self, q: &[f64], axes: usize) -> Vec<f64> {
        let mut out = vec![0.0; axes.max(self.axes())];
        for (i, m) in self.joints.iter().enumerate() {
            out[m.axis] = ((q[i] - m.offset) * m.sign).to_degrees();
        }
        out
    }

    /// Controller axis speeds (deg/s) from chain rates (rad/s).
    pub fn to_axis_speeds(&self, qdot: &[f64], axes: usize) -> Vec<f64> {
        let mut out = vec![0.0; axes.max(self.axes())];
        for (i, m) in self.joints.iter().enumerate() {
            out[m.axis] = (qdot[i] * m.sign).to_degrees();
        }
        out
    }

    /// Axis i is joint i, same direction, same zero.
    pub fn identity(dof: usize) -> Self {
        Self {
            joints: (0..dof)
                .map(|axis| AxisMap {
                    axis,
                    sign: 1.0,
                    offset: 0.0,
                })
                .collect(),
        }
    }
}

/// The KUKA axes RSI's `AIPos` and `AK` carry (A1..A6; external axes E1..E6 are not
/// mapped).
pub const RSI_AXES: usize = 6;

/// `[rsi]`, checked.
#[derive(Clone, Debug, PartialEq)]
pub struct RsiSettings {
    pub map: JointMap,
    /// `<Sen Type="...">`: the ETHERNET object's sensor type.
    pub sensor_type: String,
    /// The robot message's element with the actual axis positions (its attributes A1..A6).
    pub position_element: String,
    /// The reply's element with the axis correction (its attributes A1..A6).
    pub correction_element: String,
    /// The largest correction of one axis in one cycle (deg); `None`: the joint's velocity
    /// limit times the cycle.
    pub max_correction_deg: Option<f64>,
}

/// `[egm]` checked against the robot's joint count.
/// The longest RSI element or sensor-type name taken (KUKA's own are under 20).
pub const MAX_XML_NAME: usize = 64;
/// The largest `rsi.max_correction` (deg per cycle): 10 deg in a 4 ms cycle is 2,500 deg/s,
/// beyond any arm's axis; a larger bound is a typo, not a limit.
pub const MAX_CORRECTION_DEG: f64 = 10.0;

pub(super) fn egm_map(raw: Option<&RawEgm>, dof: usize) -> Result<JointMap, Invalid> {
    match raw {
        None => Ok(JointMap::identity(dof)),
        Some(r) => joint_map("egm", MAX_DOF, (&r.axes, &r.signs, &r.offsets), dof),
    }
}

/// `[rsi]` checked against the robot's joint count: the map as `[egm]`'s (axes 1..=6),
/// the names XML names, the bound positive. `None`: no `[rsi]` table and more joints
/// than RSI's six axes (no default map; `servoloop rsi` says so).
pub(super) fn rsi_settings(raw: Option<&RawRsi>, dof: usize) -> Result<Option<RsiSettings>, Invalid> {
    let default = RawRsi::default();
    let r = match raw {
        None if dof > RSI_AXES => return Ok(None),
        None => &default,
        Some(r) => r,
    };
    if dof > RSI_AXES && r.axes.is_none() {
        return Err((
            "rsi.axes".into(),
            format!("the robot has {dof} joints, RSI's AIPos carries {RSI_AXES} axes"),
        ));
    }
    let map = joint_map("rsi", RSI_AXES, (&r.axes, &r.signs, &r.offsets), dof)?;
    let name = |key: &str, v: &Option<String>, default: &str| {
        let v = v.clone().unwrap_or_else(|| default.into());
        let mut chars = v.chars();
        let ok = chars.next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && chars.all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
        if !ok {
            return Err((
                format!("rsi.{key}"),
                format!("must be an XML name (a letter or _, then letters, digits, _ - .), got {v:?}"),
            ));
        }
        // It goes into every reply: a name longer than any RSI configuration's would make
        // each datagram that much larger.
        if v.len() > MAX_XML_NAME {
            return Err((
                format!("rsi.{key}"),
                format!("{} characters, at most {MAX_XML_NAME}", v.len()),
            ));
        }
        Ok(v)
    };
    Ok(Some(RsiSettings {
        map,
        sensor_type: name("sensor_type", &r.sensor_type, "ImFree")?,
        position_element: name("position_element", &r.position_element, "AIPos")?,
        correction_element: name("correction_element", &r.correction_element, "AK")?,
        max_correction_deg: r
            .max_correction
            .map(|v| {
                let v = positive("rsi.max_correction", v)?;
                if v > MAX_CORRECTION_DEG {
                    return Err((
                        "rsi.max_correction".to_string(),
                        format!("{v} deg per cycle, at most {MAX_CORRECTION_DEG} (2,500 deg/s at 4 ms)"),
                    ));
                }
                Ok(v)
            })
            .transpose()?,
    }))
}

/// A joint map from its three lists (`table.axes`, `.signs`, `.offsets`): each list one
/// entry per joint, axes 1..=`max_axis` and each once, signs +1 or -1, offsets finite.
type RawMap<'a> = (&'a Option<Vec<usize>>, &'a Option<Vec<f64>>, &'a Option<Vec<f64>>);

fn joint_map(table: &str, max_axis: usize, raw: RawMap, dof: usize) -> Result<JointMap, Invalid> {
    let (axes, signs, offsets) = raw;
    let mut map = JointMap::identity(dof);
    let length = |key: &str, n: usize| {
        if n == dof {
            Ok(())
        } else {
            Err((
                format!("{table}.{key}"),
                format!("needs one value per joint ({dof}), got {n}"),
            ))
        }
    };
    if let Some(axes) = axes {
        length("axes", axes.len())?;
        for (i, &a) in axes.iter().enumerate() {
            let key = format!("{table}.axes[{i}]");
            if !(1..=max_axis).contains(&a) {
                return Err((key, format!("an axis is 1..={max_axis}, got {a}")));
            }
            if axes[..i].contains(&a) {
                return Err((key, format!("axis {a} is mapped to two joints")));
            }
            map.joints[i].axis = a - 1;
        }
    }
    if let Some(signs) = signs {
        length("signs", signs.len())?;
        for (i, &s) in signs.iter().enumerate() {
            if s != 1.0 && s != -1.0 {
                return Err((format!("{table}.signs[{i}]"), format!("must be 1 or -1, got {s}")));
            }
            map.joints[i].sign = s;
        }
    }
    if let Some(offsets) = offsets {
        length("offsets", offsets.len())?;
        for (i, &o) in offsets.iter().enumerate() {
            let key = format!("{table}.offsets[{i}]");
            let o = finite(&key, o)?;
            if o.abs() > std::f64::consts::TAU {
                return Err((
                    key,
                    format!("{o} rad: more than one turn (2 pi) from the model's zero"),
                ));
            }
            map.joints[i].offset = o;
        }
    }
    Ok(map)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_list_is_checked_and_names_its_key() {
        let raw = |axes: Option<Vec<usize>>, signs: Option<Vec<f64>>| RawEgm {
            axes,
            signs,
            offsets: None,
        };
        let m = egm_map(Some(&raw(Some(vec![2, 1]), Some(vec![-1.0, 1.0]))), 2).unwrap();
        assert_eq!(
            (m.joints[0].axis, m.joints[0].sign, m.joints[1].axis),
            (1, -1.0, 0)
        );
        let e = |r: RawEgm| egm_map(Some(&r), 2).unwrap_err();
        assert_eq!(e(raw(Some(vec![1]), None)).0, "egm.axes");
        assert_eq!(e(raw(Some(vec![1, 1]), None)).0, "egm.axes[1]");
        assert_eq!(e(raw(Some(vec![0, 1]), None)).0, "egm.axes[0]");
        assert_eq!(e(raw(None, Some(vec![1.0, 0.5]))).0, "egm.signs[1]");
        assert_eq!(egm_map(None, 3).unwrap(), JointMap::identity(3));
    }

    #[test]
    fn rsi_names_and_axes_are_checked_and_name_their_key() {
        let d = rsi_settings(None, 6).unwrap().unwrap();
        assert_eq!(rsi_settings(None, 7), Ok(None));
        assert_eq!(
            (
                d.sensor_type.as_str(),
                d.position_element.as_str(),
                d.correction_element.as_str()
            ),
            ("ImFree", "AIPos", "AK")
        );
        let e = |r: RawRsi, dof: usize| rsi_settings(Some(&r), dof).unwrap_err().0;
        let named = |v: &str| RawRsi {
            sensor_type: Some(v.into()),
            ..Default::default()
        };
        assert_eq!(e(named("Im Free"), 6), "rsi.sensor_type");
        assert_eq!(e(named("1x"), 6), "rsi.sensor_type");
        assert_eq!(e(named("a\"x"), 6), "rsi.sensor_type");
        let axes = RawRsi {
            axes: Some(vec![1, 2, 3, 4, 5, 7]),
            ..Default::default()
        };
        assert_eq!(e(axes, 6), "rsi.axes[5]");
        assert_eq!(e(RawRsi::default(), 7), "rsi.axes");
        let bound = RawRsi {
            max_correction: Some(0.0),
            ..Default::default()
        };
        assert_eq!(e(bound, 6), "rsi.max_correction");
        let huge = RawRsi {
            max_correction: Some(1e308),
            ..Default::default()
        };
        assert_eq!(e(huge, 6), "rsi.max_correction");
        let ok = RawRsi {
            max_correction: Some(MAX_CORRECTION_DEG),
            ..Default::default()
        };
        assert!(rsi_settings(Some(&ok), 6).is_ok());
        assert_eq!(e(named(&"x".repeat(MAX_XML_NAME + 1)), 6), "rsi.sensor_type");
        assert!(rsi_settings(Some(&named(&"x".repeat(MAX_XML_NAME))), 6).is_ok());
    }

    /// An offset is a joint's zero on the controller: within one turn of the model's.
    #[test]
    fn an_offset_beyond_one_turn_names_its_key() {
        let raw = |o: f64| RawEgm {
            axes: None,
            signs: None,
            offsets: Some(vec![0.0, o]),
        };
        assert_eq!(egm_map(Some(&raw(1e308)), 2).unwrap_err().0, "egm.offsets[1]");
        assert_eq!(egm_map(Some(&raw(-6.3)), 2).unwrap_err().0, "egm.offsets[1]");
        assert!(egm_map(Some(&raw(std::f64::consts::PI)), 2).is_ok());
    }
}
