//! Literature (anthropometric-table) models: the SESC equation with R computed from segment
//! mass fractions and centre-of-mass positions, and the subject's segment lengths measured from
//! the skeleton. This is the baseline the paper compares against (its "Kinect-Winter").
//!
//! Tables:
//! - Winter, *Biomechanics and Motor Control of Human Movement* (Dempster's data), table 4.1:
//!   trunk-head-neck 0.578 of body mass at 0.66 of greater trochanter → glenohumeral joint from
//!   the hip; upper arm 0.028 at 0.436; forearm+hand 0.022 at 0.682 of elbow → wrist; thigh
//!   0.100 at 0.433; shank+foot 0.061 at 0.606 of knee → ankle.
//! - de Leva, J. Biomech. 29 (1996) 1223, table 4 (male and female): head, trunk, upper arm,
//!   forearm, hand, thigh, shank and foot separately; combined here into the 9 segments.
//!
//! Mapping to a Kinect-style skeleton (approximations, documented in docs/models.md): the
//! shoulder centre stands for the glenohumeral joints (Winter) and for the cervicale (de Leva);
//! the head's length (vertex → cervicale) and the hand's length come from the subject's height
//! through de Leva's mean proportions; the foot's mass is put at the shank's distal joint, since
//! the reduced model keeps every limb's centre of mass on its line.

use nalgebra::Vector3;

use crate::body::{distal_joint, BodyPose, JointPositions, Limb};
use crate::model::Table;
use crate::recording::{Joint, Sex};

/// Segment lengths and torso geometry measured from skeletons (medians over frames).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BodyMeasurements {
    /// Limb lengths in metres, indexed by [`Limb::index`].
    pub limb_lengths_m: [f64; 8],
    /// Shoulder centre relative to the hip centre, in the torso frame.
    pub shoulder_centre_in_torso_m: [f64; 3],
    /// Left and right shoulders relative to the hip centre, in the torso frame.
    pub shoulders_in_torso_m: [[f64; 3]; 2],
    /// Left and right hips relative to the hip centre, in the torso frame.
    pub hips_in_torso_m: [[f64; 3]; 2],
    /// How many skeletons were measured.
    pub frames: usize,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The per-skeleton values [`BodyMeasurements`] takes the medians of, gathered one skeleton at
/// a time (a stream of ticks need not be held for them: 23 numbers per skeleton).
#[derive(Debug, Clone)]
pub struct SkeletonSeries {
    // 8 limb lengths + 3 (shoulder centre) + 6 (shoulders) + 6 (hips) series
    series: Vec<Vec<f64>>,
}

impl Default for SkeletonSeries {
    fn default() -> Self {
        SkeletonSeries {
            series: vec![Vec::new(); 8 + 3 + 6 + 6],
        }
    }
}

impl SkeletonSeries {
    /// Adds one skeleton, if it has all the joints the model needs.
    pub fn push(&mut self, joints: &JointPositions) {
        let Ok(pose) = BodyPose::from_joints(joints) else {
            return;
        };
        let mut lengths = [0.0; 8];
        for limb in Limb::ALL {
            match (joints[limb.proximal().index()], distal_joint(joints, limb)) {
                (Some(p), Ok(d)) => lengths[limb.index()] = (d - p).norm(),
                _ => return,
            }
        }
        let to_torso = |j: Joint| -> Vector3<f64> {
            let p = joints[j.index()].unwrap_or(pose.hip_centre_m);
            pose.torso_frame.transpose() * (p - pose.hip_centre_m)
        };
        let ls = to_torso(Joint::LeftShoulder);
        let rs = to_torso(Joint::RightShoulder);
        let lh = to_torso(Joint::LeftHip);
        let rh = to_torso(Joint::RightHip);
        let sc = (ls + rs) / 2.0;
        let values = lengths
            .iter()
            .copied()
            .chain(sc.iter().copied())
            .chain(ls.iter().copied())
            .chain(rs.iter().copied())
            .chain(lh.iter().copied())
            .chain(rh.iter().copied());
        for (s, v) in self.series.iter_mut().zip(values) {
            s.push(v);
        }
    }

    /// Adds another recording's skeletons (the medians are then over both).
    pub fn append(&mut self, mut other: SkeletonSeries) {
        for (s, o) in self.series.iter_mut().zip(other.series.iter_mut()) {
            s.append(o);
        }
    }

    /// The medians; `None` if no skeleton had every joint the model needs.
    pub fn measurements(mut self) -> Option<BodyMeasurements> {
        let frames = self.series[0].len();
        if frames == 0 {
            return None;
        }
        let m: Vec<f64> = self.series.iter_mut().map(|s| median(s)).collect();
        let v3 = |i: usize| [m[i], m[i + 1], m[i + 2]];
        Some(BodyMeasurements {
            limb_lengths_m: [m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7]],
            shoulder_centre_in_torso_m: v3(8),
            shoulders_in_torso_m: [v3(11), v3(14)],
            hips_in_torso_m: [v3(17), v3(20)],
            frames,
        })
    }
}

impl BodyMeasurements {
    /// Medians over every skeleton that has all the joints the model needs. `None` if none has.
    pub fn from_skeletons<'a>(
        skeletons: impl IntoIterator<Item = &'a JointPositions>,
    ) -> Option<BodyMeasurements> {
        let mut series = SkeletonSeries::default();
        for joints in skeletons {
            series.push(joints);
        }
        series.measurements()
    }

    /// [`BodyMeasurements::from_skeletons`] of the ticks that have a pose: the skeletons the
    /// SESC is posed from.
    pub fn from_posed_ticks<'a>(
        ticks: impl IntoIterator<Item = &'a crate::analysis::Tick>,
    ) -> Option<BodyMeasurements> {
        BodyMeasurements::from_skeletons(
            ticks
                .into_iter()
                .filter(|t| t.pose.is_some())
                .map(|t| &t.joints),
        )
    }

    fn length(&self, limb: Limb) -> f64 {
        self.limb_lengths_m[limb.index()]
    }
}

/// Why a literature model cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LiteratureError {
    #[error("the {0} table needs the subject's height (header subject.height_m)")]
    HeightNeeded(&'static str),
    #[error("the {0} table needs the subject's sex (header subject.sex)")]
    SexNeeded(&'static str),
}

/// Mass fractions (of body mass) and centre-of-mass positions (fraction of segment length from
/// the proximal end) of one table, per body side where bilateral.
struct Fractions {
    upper_arm: (f64, f64),
    forearm: (f64, f64),
    /// Hand: mass fraction, CoM from the wrist as a fraction of hand length, hand length / height.
    hand: Option<(f64, f64, f64)>,
    thigh: (f64, f64),
    shank: (f64, f64),
    /// Foot mass, placed at the shank's distal joint.
    foot: f64,
    /// Trunk mass and its CoM as a fraction of hip centre → shoulder centre, from the hip.
    trunk: (f64, f64),
    /// Head: mass, CoM from the vertex as a fraction of head length, head length / height.
    head: Option<(f64, f64, f64)>,
}

/// The fractions of a table's version; `None` for a table whose version is not chosen yet.
fn fractions(t: Table) -> Option<Fractions> {
    Some(match t {
        // Winter's combined segments: forearm+hand and shank+foot, trunk-head-neck.
        Table::Winter => Fractions {
            upper_arm: (0.028, 0.436),
            forearm: (0.022, 0.682),
            hand: None,
            thigh: (0.100, 0.433),
            shank: (0.061, 0.606),
            foot: 0.0,
            trunk: (0.578, 0.66),
            head: None,
        },
        // de Leva gives the trunk's CoM from the cervicale (51.38 %, 49.64 %); from the hip it
        // is the complement.
        Table::DeLeva(Some(Sex::Male)) => Fractions {
            upper_arm: (0.0271, 0.5772),
            forearm: (0.0162, 0.4574),
            hand: Some((0.0061, 0.7900, 8.62 / 174.1)),
            thigh: (0.1416, 0.4095),
            shank: (0.0433, 0.4459),
            foot: 0.0137,
            trunk: (0.4346, 1.0 - 0.5138),
            head: Some((0.0694, 0.5976, 24.29 / 174.1)),
        },
        Table::DeLeva(Some(Sex::Female)) => Fractions {
            upper_arm: (0.0255, 0.5754),
            forearm: (0.0138, 0.4559),
            hand: Some((0.0056, 0.7474, 7.80 / 173.5)),
            thigh: (0.1478, 0.3612),
            shank: (0.0481, 0.4416),
            foot: 0.0129,
            trunk: (0.4257, 1.0 - 0.4964),
            head: Some((0.0668, 0.5894, 24.37 / 173.5)),
        },
        Table::DeLeva(None) => return None,
    })
}

/// The literature SESC parameters for the per-side model (11 values, metres), equal on both sides
/// except for the measured lengths. Fractions are renormalised so that they sum to one.
pub(crate) fn literature_parameters(
    which: Table,
    body: &BodyMeasurements,
    height_m: Option<f64>,
) -> Result<[f64; 11], LiteratureError> {
    let tab = fractions(which).ok_or(LiteratureError::SexNeeded(which.name()))?;
    let height = match (which.needs_height(), height_m) {
        (true, None) => return Err(LiteratureError::HeightNeeded(which.name())),
        (_, h) => h.unwrap_or(0.0),
    };
    let hand_mass = tab.hand.map_or(0.0, |h| h.0);
    let head_mass = tab.head.map_or(0.0, |h| h.0);
    let arm_mass = tab.upper_arm.0 + tab.forearm.0 + hand_mass;
    let leg_mass = tab.thigh.0 + tab.shank.0 + tab.foot;
    let total = tab.trunk.0 + head_mass + 2.0 * (arm_mass + leg_mass);

    let sc = Vector3::from(body.shoulder_centre_in_torso_m);
    let mut r1 = sc * (tab.trunk.0 * tab.trunk.1);
    if let Some((m, from_vertex, len_ratio)) = tab.head {
        let head_len = len_ratio * height;
        r1 += (sc + Vector3::z() * ((1.0 - from_vertex) * head_len)) * m;
    }
    for side in 0..2 {
        r1 += Vector3::from(body.shoulders_in_torso_m[side]) * arm_mass;
        r1 += Vector3::from(body.hips_in_torso_m[side]) * leg_mass;
    }
    r1 /= total;

    let mut out = [0.0; 11];
    out[0] = r1.x;
    out[1] = r1.y;
    out[2] = r1.z;
    let sides = [
        (
            Limb::UpperArmLeft,
            Limb::ForearmLeft,
            Limb::ThighLeft,
            Limb::ShankLeft,
        ),
        (
            Limb::UpperArmRight,
            Limb::ForearmRight,
            Limb::ThighRight,
            Limb::ShankRight,
        ),
    ];
    for (side, (ua, fa, th, sh)) in sides.into_iter().enumerate() {
        let l_fa = body.length(fa);
        let distal_arm = tab.forearm.0 + hand_mass;
        // forearm+hand CoM distance from the elbow
        let mut fa_moment = tab.forearm.0 * tab.forearm.1 * l_fa;
        if let Some((m, from_wrist, len_ratio)) = tab.hand {
            fa_moment += m * (l_fa + from_wrist * len_ratio * height);
        }
        let distal_leg = tab.shank.0 + tab.foot;
        let l_sh = body.length(sh);
        let sh_moment = tab.shank.0 * tab.shank.1 * l_sh + tab.foot * l_sh;
        out[3 + side] = (tab.upper_arm.0 * tab.upper_arm.1 + distal_arm) * body.length(ua) / total;
        out[5 + side] = fa_moment / total;
        out[7 + side] = (tab.thigh.0 * tab.thigh.1 + distal_leg) * body.length(th) / total;
        out[9 + side] = sh_moment / total;
    }
    Ok(out)
}

/// The reduced (7-parameter) form: the mean of the two sides.
#[cfg(test)]
fn reduced_from_per_side(p: &[f64; 11]) -> [f64; 7] {
    [
        p[0],
        p[1],
        p[2],
        0.5 * (p[3] + p[4]),
        0.5 * (p[5] + p[6]),
        0.5 * (p[7] + p[8]),
        0.5 * (p[9] + p[10]),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A body with the paper's proportions for H = 1 (Winter's segment-length ratios).
    fn unit_body() -> BodyMeasurements {
        let trunk = 0.288;
        BodyMeasurements {
            limb_lengths_m: [0.186, 0.186, 0.146, 0.146, 0.245, 0.245, 0.246, 0.246],
            shoulder_centre_in_torso_m: [0.0, 0.0, trunk],
            shoulders_in_torso_m: [[-0.13, 0.0, trunk], [0.13, 0.0, trunk]],
            hips_in_torso_m: [[-0.09, 0.0, 0.0], [0.09, 0.0, 0.0]],
            frames: 1,
        }
    }

    #[test]
    fn winter_parameters_match_the_papers_literature_column() {
        // Table 1 of the paper, "Literature": r1z 0.1342, r2 0.0063, r3 0.0022, r6 0.0256,
        // r7 0.0085 (normalised by height). The limb values follow from Winter's table; r1z
        // depends on the trunk length the authors used, so it gets a looser bound.
        let p = literature_parameters(Table::Winter, &unit_body(), None).unwrap();
        let r = reduced_from_per_side(&p);
        assert!(r[0].abs() < 1e-12 && r[1].abs() < 1e-12);
        assert!((r[2] - 0.1342).abs() < 0.006, "r1z {}", r[2]);
        assert!((r[3] - 0.0063).abs() < 0.0002, "r2 {}", r[3]);
        assert!((r[4] - 0.0022).abs() < 0.0001, "r3 {}", r[4]);
        assert!((r[5] - 0.0256).abs() < 0.0003, "r6 {}", r[5]);
        assert!((r[6] - 0.0085).abs() < 0.0007, "r7 {}", r[6]);
    }

    #[test]
    fn de_leva_needs_height_and_gives_similar_values() {
        let body = unit_body();
        assert_eq!(
            literature_parameters(Table::DeLeva(Some(Sex::Male)), &body, None),
            Err(LiteratureError::HeightNeeded("deleva-male"))
        );
        let p = literature_parameters(Table::DeLeva(Some(Sex::Male)), &body, Some(1.0)).unwrap();
        let w = literature_parameters(Table::Winter, &body, None).unwrap();
        for i in 2..11 {
            assert!(
                (p[i] - w[i]).abs() < 0.4 * w[i].abs(),
                "param {i}: {} vs {}",
                p[i],
                w[i]
            );
        }
    }
}
