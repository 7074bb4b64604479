//! `[egm]`: how the robot controller's axes map onto the model's joints, for the EGM
//! adapter (`servoloop egm`): `q = sign * rad(egm) + offset`. ABB's joint zero and
//! direction are usually the model's (the default, identity map), but a URDF from another
//! source may count a joint the other way or from another zero.

use super::ranges::finite;
use super::raw::RawEgm;
use super::validate::Invalid;
use crate::kinematics::MAX_DOF;

/// How one EGM axis maps onto a chain joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisMap {
    /// The index of the axis in EGM's `joints` (0-based; the TOML counts from 1).
    pub axis: usize,
    /// +1 or -1.
    pub sign: f64,
    /// rad: the model's position where the robot's axis reads 0.
    pub offset: f64,
}

/// The chain's joints, each from an EGM axis, in joint order.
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

    /// Chain positions (rad) from EGM's joints (deg); `None` if an axis is missing or a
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

    /// EGM joints (deg) from chain positions (rad), at least `axes` long (axes no joint
    /// maps to: 0).
    pub fn to_egm_positions(&self, q: &[f64], axes: usize) -> Vec<f64> {
        let mut out = vec![0.0; axes.max(self.axes())];
        for (i, m) in self.joints.iter().enumerate() {
            out[m.axis] = ((q[i] - m.offset) * m.sign).to_degrees();
        }
        out
    }

    /// EGM speeds (deg/s) from chain rates (rad/s).
    pub fn to_egm_speeds(&self, qdot: &[f64], axes: usize) -> Vec<f64> {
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

/// `[egm]` checked against the robot's joint count: each list one entry per joint, axes
/// 1..=MAX_DOF and each once, signs +1 or -1, offsets finite.
pub(super) fn egm_map(raw: Option<&RawEgm>, dof: usize) -> Result<JointMap, Invalid> {
    let mut map = JointMap::identity(dof);
    let Some(raw) = raw else {
        return Ok(map);
    };
    let length = |key: &str, n: usize| {
        if n == dof {
            Ok(())
        } else {
            Err((
                format!("egm.{key}"),
                format!("needs one value per joint ({dof}), got {n}"),
            ))
        }
    };
    if let Some(axes) = &raw.axes {
        length("axes", axes.len())?;
        for (i, &a) in axes.iter().enumerate() {
            let key = format!("egm.axes[{i}]");
            if !(1..=MAX_DOF).contains(&a) {
                return Err((key, format!("an EGM axis is 1..={MAX_DOF}, got {a}")));
            }
            if axes[..i].contains(&a) {
                return Err((key, format!("axis {a} is mapped to two joints")));
            }
            map.joints[i].axis = a - 1;
        }
    }
    if let Some(signs) = &raw.signs {
        length("signs", signs.len())?;
        for (i, &s) in signs.iter().enumerate() {
            if s != 1.0 && s != -1.0 {
                return Err((format!("egm.signs[{i}]"), format!("must be 1 or -1, got {s}")));
            }
            map.joints[i].sign = s;
        }
    }
    if let Some(offsets) = &raw.offsets {
        length("offsets", offsets.len())?;
        for (i, &o) in offsets.iter().enumerate() {
            map.joints[i].offset = finite(&format!("egm.offsets[{i}]"), o)?;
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
}
