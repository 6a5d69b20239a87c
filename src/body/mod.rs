//! The 9-segment body model of `docs/spec/sesc-model.md` and the SESC equation.
//!
//! Everything here is in the board (world) frame, metres. A [`BodyPose`] holds what the SESC
//! needs from a skeleton: the root origin `d1` (hip centre), the torso frame `A1` and the unit
//! direction of each of the 8 limb segments. The SESC is linear in those, which is why the mean
//! pose of a static posture gives exactly the mean regressor row.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use crate::recording::{Joint, JOINT_COUNT};

/// Joint positions in the board frame, indexed by [`Joint::index`].
pub type JointPositions = [Option<Vector3<f64>>; JOINT_COUNT];

/// The 8 limb segments, each represented by its unit direction proximal → distal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Limb {
    UpperArmLeft,
    UpperArmRight,
    ForearmLeft,
    ForearmRight,
    ThighLeft,
    ThighRight,
    ShankLeft,
    ShankRight,
}

impl Limb {
    pub const ALL: [Limb; 8] = [
        Limb::UpperArmLeft,
        Limb::UpperArmRight,
        Limb::ForearmLeft,
        Limb::ForearmRight,
        Limb::ThighLeft,
        Limb::ThighRight,
        Limb::ShankLeft,
        Limb::ShankRight,
    ];

    pub fn index(self) -> usize {
        self as usize
    }

    pub fn name(self) -> &'static str {
        match self {
            Limb::UpperArmLeft => "upper arm L",
            Limb::UpperArmRight => "upper arm R",
            Limb::ForearmLeft => "forearm L",
            Limb::ForearmRight => "forearm R",
            Limb::ThighLeft => "thigh L",
            Limb::ThighRight => "thigh R",
            Limb::ShankLeft => "shank L",
            Limb::ShankRight => "shank R",
        }
    }

    /// Proximal joint.
    pub fn proximal(self) -> Joint {
        match self {
            Limb::UpperArmLeft => Joint::LeftShoulder,
            Limb::UpperArmRight => Joint::RightShoulder,
            Limb::ForearmLeft => Joint::LeftElbow,
            Limb::ForearmRight => Joint::RightElbow,
            Limb::ThighLeft => Joint::LeftHip,
            Limb::ThighRight => Joint::RightHip,
            Limb::ShankLeft => Joint::LeftKnee,
            Limb::ShankRight => Joint::RightKnee,
        }
    }

    /// Distal joints in order of preference: the wrist (ankle) where a tracker gives one, else
    /// the hand (foot), as `sesc-model.md` says.
    pub fn distal_candidates(self) -> &'static [Joint] {
        match self {
            Limb::UpperArmLeft => &[Joint::LeftElbow],
            Limb::UpperArmRight => &[Joint::RightElbow],
            Limb::ForearmLeft => &[Joint::LeftWrist, Joint::LeftHand],
            Limb::ForearmRight => &[Joint::RightWrist, Joint::RightHand],
            Limb::ThighLeft => &[Joint::LeftKnee],
            Limb::ThighRight => &[Joint::RightKnee],
            Limb::ShankLeft => &[Joint::LeftAnkle, Joint::LeftFoot],
            Limb::ShankRight => &[Joint::RightAnkle, Joint::RightFoot],
        }
    }
}

/// Joints without which no pose can be computed.
pub const REQUIRED_JOINTS: [Joint; 12] = [
    Joint::LeftShoulder,
    Joint::RightShoulder,
    Joint::LeftHip,
    Joint::RightHip,
    Joint::LeftElbow,
    Joint::RightElbow,
    Joint::LeftHand,
    Joint::RightHand,
    Joint::LeftKnee,
    Joint::RightKnee,
    Joint::LeftFoot,
    Joint::RightFoot,
];

/// Why a skeleton gives no pose.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    #[error("joint {0} is missing")]
    MissingJoint(&'static str),
    #[error("segment {0} has zero length")]
    DegenerateSegment(&'static str),
}

/// What the SESC needs from one skeleton, in the board frame.
///
/// For a single skeleton `torso_frame` is a rotation and the directions are unit vectors; the
/// mean of several poses (a static posture) is kept as the plain elementwise mean, because the
/// SESC regressor is linear in these quantities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyPose {
    /// `d1`: the hip centre, metres.
    pub hip_centre_m: Vector3<f64>,
    /// `A1`: columns x (to the right), y (anterior), z (up along the trunk).
    pub torso_frame: Matrix3<f64>,
    /// Unit direction of each limb, indexed by [`Limb::index`].
    pub limb_directions: [Vector3<f64>; 8],
    /// Per limb ([`Limb::index`]), the standard deviation of each component of its direction
    /// beyond the tracker's own error: 0 for a limb whose joints were measured,
    /// [`INFERRED_FOREARM_DIRECTION_SD`] for a forearm whose hand was absent and whose
    /// direction was inferred ([`BodyPose::from_joints_inferring_hands`]). It widens the CoM's
    /// sd (`profile::Estimator::com_sd_mm`) by the limb's parameter times this.
    pub inferred_direction_sd: [f64; 8],
}

/// The sd of each component of an inferred forearm's unit direction (the forearm put along
/// the upper arm, the elbow's flexion unknown). The elbow flexes 0–150°; a forearm at flexion
/// θ lies |Δu| = 2·sin(θ/2) from the straight arm's direction, and with θ uniform over that
/// range E|Δu|² = 2·(1 − E cos θ) = 2·(1 − sin 150° / 150°(rad)) = 1.62: an rms of 1.27 over
/// three components, 0.73 each. Deliberately the "nothing known about the elbow" figure: a
/// quiet stance bends it 10–30°, where the straight-arm guess is within 0.2–0.5.
pub const INFERRED_FOREARM_DIRECTION_SD: f64 = 0.73;

fn joint(joints: &JointPositions, j: Joint) -> Result<Vector3<f64>, PoseError> {
    joints[j.index()].ok_or(PoseError::MissingJoint(j.name()))
}

fn unit(v: Vector3<f64>, what: &'static str) -> Result<Vector3<f64>, PoseError> {
    let n = v.norm();
    if n > 1e-9 && n.is_finite() {
        Ok(v / n)
    } else {
        Err(PoseError::DegenerateSegment(what))
    }
}

/// The distal joint a limb uses in this skeleton (wrist/ankle if present, else hand/foot).
pub fn distal_joint(joints: &JointPositions, limb: Limb) -> Result<Vector3<f64>, PoseError> {
    let candidates = limb.distal_candidates();
    for j in candidates {
        if let Some(p) = joints[j.index()] {
            return Ok(p);
        }
    }
    Err(PoseError::MissingJoint(
        candidates[candidates.len() - 1].name(),
    ))
}

impl BodyPose {
    /// The pose of one skeleton given in the board frame.
    pub fn from_joints(joints: &JointPositions) -> Result<BodyPose, PoseError> {
        let ls = joint(joints, Joint::LeftShoulder)?;
        let rs = joint(joints, Joint::RightShoulder)?;
        let lh = joint(joints, Joint::LeftHip)?;
        let rh = joint(joints, Joint::RightHip)?;
        let hip_centre = (lh + rh) / 2.0;
        let shoulder_centre = (ls + rs) / 2.0;
        let x = unit((rs - ls) + (rh - lh), "torso (width)")?;
        let up = shoulder_centre - hip_centre;
        let z = unit(up - x * x.dot(&up), "torso (height)")?;
        let y = z.cross(&x);
        let torso_frame = Matrix3::from_columns(&[x, y, z]);
        let mut limb_directions = [Vector3::zeros(); 8];
        for limb in Limb::ALL {
            let p = joint(joints, limb.proximal())?;
            let d = distal_joint(joints, limb)?;
            limb_directions[limb.index()] = unit(d - p, limb.name())?;
        }
        Ok(BodyPose {
            hip_centre_m: hip_centre,
            torso_frame,
            limb_directions,
            inferred_direction_sd: [0.0; 8],
        })
    }

    /// [`BodyPose::from_joints`], but a forearm whose hand (and wrist) is absent while its
    /// shoulder and elbow are given is inferred rather than the whole pose lost: it is put
    /// along its upper arm (the straight arm) and its direction's sd set to
    /// [`INFERRED_FOREARM_DIRECTION_SD`]. The hand's and forearm's share of the body's mass is
    /// about 2 % (the SESC's forearm parameter, 4–7 mm), so the inferred CoM is off by at most
    /// twice that and its sd says by how much; dropping the CoM sample (and, at 15 Hz, every
    /// tick of a long absence) for so small a share is what a user would not want. Any other
    /// missing joint still gives no pose. The one place the signal path makes its poses
    /// ([`crate::analysis::Tick`], live and offline alike).
    pub fn from_joints_inferring_hands(joints: &JointPositions) -> Result<BodyPose, PoseError> {
        let mut filled = *joints;
        let mut inferred = [false; 8];
        for (forearm, upper) in [
            (Limb::ForearmLeft, Limb::UpperArmLeft),
            (Limb::ForearmRight, Limb::UpperArmRight),
        ] {
            if distal_joint(joints, forearm).is_ok() {
                continue;
            }
            let (Some(s), Some(e)) = (
                joints[upper.proximal().index()],
                joints[forearm.proximal().index()],
            ) else {
                continue;
            };
            // the hand one upper arm's length along the upper arm (only its direction counts)
            let hand = *forearm
                .distal_candidates()
                .last()
                .unwrap_or(&Joint::LeftHand);
            filled[hand.index()] = Some(e + (e - s));
            inferred[forearm.index()] = true;
        }
        let mut pose = BodyPose::from_joints(&filled)?;
        for (sd, inferred) in pose.inferred_direction_sd.iter_mut().zip(inferred) {
            if inferred {
                *sd = INFERRED_FOREARM_DIRECTION_SD;
            }
        }
        Ok(pose)
    }

    /// True when a limb's direction was inferred, not measured
    /// ([`BodyPose::from_joints_inferring_hands`]).
    pub fn is_inferred(&self) -> bool {
        self.inferred_direction_sd.iter().any(|&sd| sd != 0.0)
    }

    pub fn direction(&self, limb: Limb) -> Vector3<f64> {
        self.limb_directions[limb.index()]
    }

    /// The elementwise mean of poses (see the type's note). `None` for an empty set.
    pub fn mean<'a>(poses: impl IntoIterator<Item = &'a BodyPose>) -> Option<BodyPose> {
        let mut n = 0usize;
        let mut acc = BodyPose {
            hip_centre_m: Vector3::zeros(),
            torso_frame: Matrix3::zeros(),
            limb_directions: [Vector3::zeros(); 8],
            inferred_direction_sd: [0.0; 8],
        };
        for p in poses {
            n += 1;
            acc.hip_centre_m += p.hip_centre_m;
            acc.torso_frame += p.torso_frame;
            for (a, d) in acc.limb_directions.iter_mut().zip(p.limb_directions.iter()) {
                *a += d;
            }
            // the same guess in every pose: its errors add up, the mean keeps the mean sd
            for (a, d) in acc
                .inferred_direction_sd
                .iter_mut()
                .zip(p.inferred_direction_sd.iter())
            {
                *a += d;
            }
        }
        if n == 0 {
            return None;
        }
        let k = 1.0 / n as f64;
        acc.hip_centre_m *= k;
        acc.torso_frame *= k;
        for a in acc.limb_directions.iter_mut() {
            *a *= k;
        }
        for a in acc.inferred_direction_sd.iter_mut() {
            *a *= k;
        }
        Some(acc)
    }
}

/// Which SESC parametrisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelKind {
    /// 7 parameters: r1 (3), r2, r3, r6, r7, with left/right symmetry (the paper's model).
    Reduced,
    /// 11 parameters: r1 (3) and one per limb segment and side.
    PerSide,
}

impl ModelKind {
    /// Every parametrisation, in the order the command line lists them.
    pub const ALL: [ModelKind; 2] = [ModelKind::Reduced, ModelKind::PerSide];

    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Reduced => "reduced",
            ModelKind::PerSide => "per-side",
        }
    }
}

/// A SESC structure: the parametrisation and which device-correction terms are included.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct SescModel {
    pub kind: ModelKind,
    /// Two extra parameters `(ox, oy)` added to the CoM's ground projection.
    pub board_offset: bool,
    /// Twelve extra parameters W ([`TRUNK_TERMS`]): the ground projection moved by a linear
    /// function of A1's entries, W·vec(A1), the part of a tracker's trunk-joint error that follows the trunk's
    /// orientation (docs/spec/sesc-model.md, "Trunk-orientation terms"). Absent (false) in
    /// profiles written before it.
    #[serde(default)]
    pub trunk_terms: bool,
}

/// The number of trunk-orientation terms: W is 2 (the CoM's x, y) × 9 (A1's entries) less the
/// six that would duplicate r1 (see `TRUNK_PARAMETERS`).
pub const TRUNK_TERMS: usize = 12;

/// Whether the parameter named `name` corrects the devices (the board offset, the trunk
/// terms) rather than describing the body: 0 is an answer for it (the devices need no
/// correction), so it is never flagged as weak and its relative std means nothing.
pub fn is_device_correction(name: &str) -> bool {
    OFFSET_PARAMETERS
        .iter()
        .chain(&TRUNK_PARAMETERS)
        .any(|p| p.name == name)
}

/// Whether the parameter named `name` is a trunk-orientation term (reports list them apart:
/// 12 device corrections are not what a therapist reads a profile for).
pub fn is_trunk_term(name: &str) -> bool {
    TRUNK_PARAMETERS.iter().any(|p| p.name == name)
}

/// The trunk-orientation terms of a report in one line: "12 trunk-orientation terms (device
/// corrections), the largest wx23 = 0.0412 m"; None when there are none. `named` are the
/// report's (name, value m) pairs.
pub fn trunk_terms_summary<'a>(named: impl IntoIterator<Item = (&'a str, f64)>) -> Option<String> {
    let terms: Vec<(&str, f64)> = named
        .into_iter()
        .filter(|(n, _)| is_trunk_term(n))
        .collect();
    let (name, value) = terms
        .iter()
        .copied()
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))?;
    Some(format!(
        "{} trunk-orientation terms (device corrections), the largest {name} = {value:.4} m",
        terms.len()
    ))
}

/// What one parameter stands for, for reports and for naming segments that lack excitation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ParameterInfo {
    /// Short name as in the paper (`r1x`, `r2`, `r6L`, `ox`).
    pub name: &'static str,
    /// The body part it describes, in words.
    pub segment: &'static str,
}

const REDUCED_PARAMETERS: [ParameterInfo; 7] = [
    ParameterInfo {
        name: "r1x",
        segment: "torso (medio-lateral)",
    },
    ParameterInfo {
        name: "r1y",
        segment: "torso (anterior)",
    },
    ParameterInfo {
        name: "r1z",
        segment: "torso (along the trunk)",
    },
    ParameterInfo {
        name: "r2",
        segment: "upper arms",
    },
    ParameterInfo {
        name: "r3",
        segment: "forearms",
    },
    ParameterInfo {
        name: "r6",
        segment: "thighs",
    },
    ParameterInfo {
        name: "r7",
        segment: "shanks",
    },
];

const PER_SIDE_PARAMETERS: [ParameterInfo; 11] = [
    ParameterInfo {
        name: "r1x",
        segment: "torso (medio-lateral)",
    },
    ParameterInfo {
        name: "r1y",
        segment: "torso (anterior)",
    },
    ParameterInfo {
        name: "r1z",
        segment: "torso (along the trunk)",
    },
    ParameterInfo {
        name: "r2L",
        segment: "left upper arm",
    },
    ParameterInfo {
        name: "r2R",
        segment: "right upper arm",
    },
    ParameterInfo {
        name: "r3L",
        segment: "left forearm",
    },
    ParameterInfo {
        name: "r3R",
        segment: "right forearm",
    },
    ParameterInfo {
        name: "r6L",
        segment: "left thigh",
    },
    ParameterInfo {
        name: "r6R",
        segment: "right thigh",
    },
    ParameterInfo {
        name: "r7L",
        segment: "left shank",
    },
    ParameterInfo {
        name: "r7R",
        segment: "right shank",
    },
];

/// The trunk-orientation terms in W's order: for the CoM's x, A1[c, k] with c = 2, 3, then for
/// its y, A1[c, k] with c = 1, 3 (k = 1..3, c fastest); named `w{axis}{c}{k}` (1-based). A1's
/// own row on each axis is left out: `A1[x, k]` on x and `A1[y, k]` on y are r1k's columns
/// there, so with all 18 entries three directions of (r1, W) would not be determined by the
/// data at all. Without them they are only near upright, to first order
/// ([`SescModel::is_split_by_prior`]).
const TRUNK_PARAMETERS: [ParameterInfo; TRUNK_TERMS] = [
    ParameterInfo {
        name: "wx21",
        segment: "trunk orientation: CoM x per A1[2,1]",
    },
    ParameterInfo {
        name: "wx31",
        segment: "trunk orientation: CoM x per A1[3,1]",
    },
    ParameterInfo {
        name: "wx22",
        segment: "trunk orientation: CoM x per A1[2,2]",
    },
    ParameterInfo {
        name: "wx32",
        segment: "trunk orientation: CoM x per A1[3,2]",
    },
    ParameterInfo {
        name: "wx23",
        segment: "trunk orientation: CoM x per A1[2,3]",
    },
    ParameterInfo {
        name: "wx33",
        segment: "trunk orientation: CoM x per A1[3,3]",
    },
    ParameterInfo {
        name: "wy11",
        segment: "trunk orientation: CoM y per A1[1,1]",
    },
    ParameterInfo {
        name: "wy31",
        segment: "trunk orientation: CoM y per A1[3,1]",
    },
    ParameterInfo {
        name: "wy12",
        segment: "trunk orientation: CoM y per A1[1,2]",
    },
    ParameterInfo {
        name: "wy32",
        segment: "trunk orientation: CoM y per A1[3,2]",
    },
    ParameterInfo {
        name: "wy13",
        segment: "trunk orientation: CoM y per A1[1,3]",
    },
    ParameterInfo {
        name: "wy33",
        segment: "trunk orientation: CoM y per A1[3,3]",
    },
];

const OFFSET_PARAMETERS: [ParameterInfo; 2] = [
    ParameterInfo {
        name: "ox",
        segment: "board offset x",
    },
    ParameterInfo {
        name: "oy",
        segment: "board offset y",
    },
];

impl SescModel {
    pub const REDUCED: SescModel = SescModel {
        kind: ModelKind::Reduced,
        board_offset: false,
        trunk_terms: false,
    };

    /// A model without the trunk-orientation terms.
    pub fn new(kind: ModelKind, board_offset: bool) -> SescModel {
        SescModel {
            kind,
            board_offset,
            trunk_terms: false,
        }
    }

    /// This model with the trunk-orientation terms on or off.
    pub fn with_trunk_terms(self, trunk_terms: bool) -> SescModel {
        SescModel {
            trunk_terms,
            ..self
        }
    }

    /// Whether the parameter named `name` is, in this model, told from the corrections by the
    /// prior alone: with the trunk terms, r1's three. Near upright A1 ≈ I + [ω]×, so to first
    /// order r1's ground columns (1, −ω_z, ω_y on x; ω_z, 1, −ω_x on y) are the offset's and
    /// the trunk terms' own; only second-order terms tell them apart, and r1's std stays near
    /// its prior's however many postures are held. The ground projection depends on the sum,
    /// which the data do determine (its share of the CoM's error is what the stop rule
    /// judges); r1's relative std is no test of it.
    pub fn is_split_by_prior(&self, name: &str) -> bool {
        self.trunk_terms && matches!(name, "r1x" | "r1y" | "r1z")
    }

    /// The model's name in reports: `reduced`, `per-side + offset + trunk terms`.
    pub fn label(&self) -> String {
        format!(
            "{}{}{}",
            self.kind.name(),
            if self.board_offset { " + offset" } else { "" },
            if self.trunk_terms {
                " + trunk terms"
            } else {
                ""
            }
        )
    }

    /// The parameters in the order of the vector R.
    pub fn parameters(&self) -> Vec<ParameterInfo> {
        let mut v: Vec<ParameterInfo> = match self.kind {
            ModelKind::Reduced => REDUCED_PARAMETERS.to_vec(),
            ModelKind::PerSide => PER_SIDE_PARAMETERS.to_vec(),
        };
        if self.board_offset {
            v.extend_from_slice(&OFFSET_PARAMETERS);
        }
        if self.trunk_terms {
            v.extend_from_slice(&TRUNK_PARAMETERS);
        }
        v
    }

    pub fn parameter_count(&self) -> usize {
        self.body_parameter_count() + self.correction_count()
    }

    /// The parameters of the body's mass distribution: r1 and the limbs'.
    pub fn body_parameter_count(&self) -> usize {
        match self.kind {
            ModelKind::Reduced => 7,
            ModelKind::PerSide => 11,
        }
    }

    /// The device-correction parameters after the body's: the board offset's, then the trunk
    /// terms'.
    fn correction_count(&self) -> usize {
        (if self.board_offset { 2 } else { 0 }) + if self.trunk_terms { TRUNK_TERMS } else { 0 }
    }

    /// The index in R of the parameter that multiplies `limb`'s direction (in the reduced
    /// model the two sides share one). The regressor's limb columns are laid out by it.
    pub fn limb_parameter(&self, limb: Limb) -> usize {
        match self.kind {
            ModelKind::Reduced => 3 + limb.index() / 2,
            ModelKind::PerSide => 3 + limb.index(),
        }
    }

    /// The sd (m, each axis) the pose's inferred limbs add to its CoM: a limb's direction
    /// error moves the CoM by its parameter times that error, so
    /// √Σ (r_limb · [`BodyPose::inferred_direction_sd`])². 0 for a measured pose.
    pub fn inferred_com_sd_m(&self, pose: &BodyPose, parameters_m: &[f64]) -> f64 {
        Limb::ALL
            .iter()
            .map(|&l| {
                let r = parameters_m
                    .get(self.limb_parameter(l))
                    .copied()
                    .unwrap_or(0.0);
                let sd = pose.inferred_direction_sd[l.index()];
                if r.is_finite() && sd.is_finite() {
                    (r * sd).powi(2)
                } else {
                    0.0
                }
            })
            .sum::<f64>()
            .sqrt()
    }

    /// `B` of `C = d1 + B·R` (3 × parameter_count), from a pose.
    pub fn regressor(&self, pose: &BodyPose) -> DMatrix<f64> {
        let mut b = DMatrix::zeros(3, self.parameter_count());
        self.for_each_column(pose, |col, v| b.set_column(col, &v));
        b
    }

    /// The regressor's columns in order, each with its index: the torso frame's three, the
    /// limbs' (summed over the sides in the reduced model), then the board offset's x and y,
    /// then the trunk terms' (A1's entries on the x row, then on the y row).
    /// The one place the column layout is written; [`SescModel::regressor`] and
    /// [`SescModel::centre_of_mass`] both walk it.
    fn for_each_column(&self, pose: &BodyPose, mut f: impl FnMut(usize, Vector3<f64>)) {
        let mut next = 0;
        let mut emit = |v: Vector3<f64>| {
            f(next, v);
            next += 1;
        };
        for col in 0..3 {
            emit(pose.torso_frame.column(col).into_owned());
        }
        // The limbs' columns come from `limb_parameter`, so the two cannot disagree: in the
        // reduced model both sides add into their shared column (0 + u_L + u_R is u_L + u_R
        // exactly).
        let limb_columns = self.body_parameter_count() - 3;
        let mut limbs = [Vector3::zeros(); 8];
        for l in Limb::ALL {
            limbs[self.limb_parameter(l) - 3] += pose.direction(l);
        }
        limbs[..limb_columns].iter().for_each(|&v| emit(v));
        if self.board_offset {
            emit(Vector3::x());
            emit(Vector3::y());
        }
        if self.trunk_terms {
            let a = &pose.torso_frame;
            for axis in 0..2 {
                for k in 0..3 {
                    // A1[axis, k] on `axis` is r1k's own column there (`TRUNK_PARAMETERS`)
                    for c in (0..3).filter(|&c| c != axis) {
                        let mut v = Vector3::zeros();
                        v[axis] = a[(c, k)];
                        emit(v);
                    }
                }
            }
        }
    }

    /// The whole-body centre of mass, board frame, metres.
    pub fn centre_of_mass(&self, pose: &BodyPose, parameters_m: &[f64]) -> Vector3<f64> {
        if parameters_m.len() != self.parameter_count() {
            // The product's own dimension check says what is wrong.
            return self.centre_of_mass_by_regressor(pose, parameters_m);
        }
        // `B·R` column by column in the order nalgebra's product with the regressor takes
        // (`y = b₀·r₀`, then `y = b_j·r_j + y`): the same f64s without the regressor's
        // allocations, since this runs on every tick (`centre_of_mass_is_the_regressors_product`).
        let mut bc = Vector3::zeros();
        self.for_each_column(pose, |j, column| {
            bc = if j == 0 {
                column * parameters_m[0]
            } else {
                column * parameters_m[j] + bc
            };
        });
        pose.hip_centre_m + bc
    }

    /// [`SescModel::centre_of_mass`] as `d1 + B·R` with the regressor.
    fn centre_of_mass_by_regressor(&self, pose: &BodyPose, parameters_m: &[f64]) -> Vector3<f64> {
        let r = DVector::from_column_slice(parameters_m);
        let bc = self.regressor(pose) * r;
        pose.hip_centre_m + Vector3::new(bc[0], bc[1], bc[2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn standing() -> JointPositions {
        let mut j: JointPositions = [None; JOINT_COUNT];
        let mut set = |k: Joint, x: f64, y: f64, z: f64| j[k.index()] = Some(Vector3::new(x, y, z));
        set(Joint::LeftHip, -0.1, 0.0, 0.9);
        set(Joint::RightHip, 0.1, 0.0, 0.9);
        set(Joint::LeftShoulder, -0.2, 0.0, 1.4);
        set(Joint::RightShoulder, 0.2, 0.0, 1.4);
        set(Joint::LeftElbow, -0.2, 0.0, 1.1);
        set(Joint::RightElbow, 0.2, 0.0, 1.1);
        set(Joint::LeftHand, -0.2, 0.0, 0.85);
        set(Joint::RightHand, 0.2, 0.3, 1.1);
        set(Joint::LeftKnee, -0.1, 0.02, 0.5);
        set(Joint::RightKnee, 0.1, 0.02, 0.5);
        set(Joint::LeftFoot, -0.1, 0.0, 0.08);
        set(Joint::RightFoot, 0.1, 0.0, 0.08);
        j
    }

    /// The centre of mass without the regressor is its product, to the bit, for every model.
    #[test]
    fn centre_of_mass_is_the_regressors_product() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut value = || {
            // xorshift: values of both signs and several sizes
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 4.0 - 2.0
        };
        for _ in 0..500 {
            let mut v = || Vector3::new(value(), value(), value());
            let pose = BodyPose {
                hip_centre_m: v(),
                torso_frame: Matrix3::from_columns(&[v(), v(), v()]),
                limb_directions: std::array::from_fn(|_| v()),
                inferred_direction_sd: [0.0; 8],
            };
            for kind in ModelKind::ALL {
                for board_offset in [false, true] {
                    for trunk in [false, true] {
                        let model = SescModel::new(kind, board_offset).with_trunk_terms(trunk);
                        let r: Vec<f64> = (0..model.parameter_count()).map(|_| value()).collect();
                        assert_eq!(
                            model.centre_of_mass(&pose, &r),
                            model.centre_of_mass_by_regressor(&pose, &r),
                            "{kind:?}, offset {board_offset}, trunk terms {trunk}"
                        );
                    }
                }
            }
        }
    }

    /// The regressor's columns are what the parameter table says: the torso frame's axes, each
    /// limb's direction (both sides' sum in the reduced model), the board offset's unit axes.
    #[test]
    fn each_parameter_multiplies_the_column_its_name_says() {
        let pose = BodyPose::from_joints(&standing()).unwrap();
        let u = |l: Limb| pose.direction(l);
        for kind in ModelKind::ALL {
            for (board_offset, trunk) in
                [(false, false), (true, false), (false, true), (true, true)]
            {
                let model = SescModel::new(kind, board_offset).with_trunk_terms(trunk);
                let b = model.regressor(&pose);
                let names: Vec<&str> = model.parameters().iter().map(|p| p.name).collect();
                assert_eq!(names.len(), b.ncols());
                for l in Limb::ALL {
                    let j = model.limb_parameter(l);
                    let expected = match kind {
                        ModelKind::Reduced => {
                            let pair = Limb::ALL[l.index() ^ 1];
                            assert_eq!(model.limb_parameter(pair), j, "{kind:?} {l:?}");
                            u(l) + u(pair)
                        }
                        ModelKind::PerSide => u(l),
                    };
                    assert_eq!(b.column(j).into_owned(), expected, "{kind:?} {l:?}");
                    // the name is the limb's segment: r2/r3/r6/r7 for upper arm, forearm,
                    // thigh, shank, with its side in the per-side model
                    let number = ["r2", "r3", "r6", "r7"][l.index() / 2];
                    assert!(names[j].starts_with(number), "{kind:?} {l:?}: {}", names[j]);
                    if kind == ModelKind::PerSide {
                        let side = ["L", "R"][l.index() % 2];
                        assert!(names[j].ends_with(side), "{l:?}: {}", names[j]);
                    }
                }
                for axis in 0..3 {
                    assert_eq!(b.column(axis), pose.torso_frame.column(axis));
                }
                let body = model.body_parameter_count();
                if board_offset {
                    assert_eq!((names[body], names[body + 1]), ("ox", "oy"));
                    assert_eq!(b.column(body).into_owned(), Vector3::x());
                    assert_eq!(b.column(body + 1).into_owned(), Vector3::y());
                }
                let first = body + if board_offset { 2 } else { 0 };
                assert_eq!(b.ncols(), first + if trunk { TRUNK_TERMS } else { 0 });
                if trunk {
                    // w{axis}{c+1}{k+1} multiplies A1[c, k] on that axis alone; no c = axis
                    let entries: Vec<(usize, usize, usize)> = (0..2)
                        .flat_map(|axis| {
                            (0..3).flat_map(move |k| {
                                (0..3)
                                    .filter(move |&c| c != axis)
                                    .map(move |c| (axis, k, c))
                            })
                        })
                        .collect();
                    assert_eq!(entries.len(), TRUNK_TERMS);
                    for (name, &(axis, k, c)) in names[first..].iter().zip(&entries) {
                        let expected = format!("w{}{}{}", ["x", "y"][axis], c + 1, k + 1);
                        assert_eq!(*name, expected);
                        let mut v = Vector3::zeros();
                        v[axis] = pose.torso_frame[(c, k)];
                        let j = names.iter().position(|n| n == name).unwrap();
                        assert_eq!(b.column(j).into_owned(), v, "{name}");
                        assert!(is_device_correction(name));
                    }
                }
                for name in &names[..body] {
                    assert!(!is_device_correction(name), "{name}");
                }
            }
        }
    }

    /// An old profile's model (no `trunk_terms` key) reads as a model without them.
    #[test]
    fn a_model_written_before_the_trunk_terms_reads_without_them() {
        let m: SescModel =
            serde_json::from_str(r#"{"kind": "reduced", "board_offset": true}"#).unwrap();
        assert_eq!(m, SescModel::new(ModelKind::Reduced, true));
        assert_eq!(m.parameter_count(), 9);
        assert_eq!(m.with_trunk_terms(true).parameter_count(), 21);
    }

    #[test]
    fn torso_frame_of_upright_subject_facing_y_is_identity() {
        let pose = BodyPose::from_joints(&standing()).unwrap();
        assert!((pose.torso_frame - Matrix3::identity()).norm() < 1e-12);
        assert!((pose.hip_centre_m - Vector3::new(0.0, 0.0, 0.9)).norm() < 1e-12);
        assert!((pose.direction(Limb::ForearmRight) - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn wrist_is_preferred_to_hand() {
        let mut j = standing();
        j[Joint::RightWrist.index()] = Some(Vector3::new(0.2, 0.0, 0.8));
        let pose = BodyPose::from_joints(&j).unwrap();
        assert!((pose.direction(Limb::ForearmRight) - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    }

    #[test]
    fn missing_joint_is_named() {
        let mut j = standing();
        j[Joint::LeftKnee.index()] = None;
        assert_eq!(
            BodyPose::from_joints(&j),
            Err(PoseError::MissingJoint("left_knee"))
        );
    }

    #[test]
    fn reduced_model_equals_per_side_with_equal_sides() {
        let pose = BodyPose::from_joints(&standing()).unwrap();
        let reduced = [0.01, 0.02, 0.23, 0.011, 0.004, 0.045, 0.015];
        let per_side = [
            0.01, 0.02, 0.23, 0.011, 0.011, 0.004, 0.004, 0.045, 0.045, 0.015, 0.015,
        ];
        let a = SescModel::REDUCED.centre_of_mass(&pose, &reduced);
        let b = SescModel::new(ModelKind::PerSide, false).centre_of_mass(&pose, &per_side);
        assert!((a - b).norm() < 1e-15);
    }

    #[test]
    fn board_offset_moves_only_the_ground_projection() {
        let pose = BodyPose::from_joints(&standing()).unwrap();
        let base = [0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0];
        let with = [0.0, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.005, -0.01];
        let a = SescModel::REDUCED.centre_of_mass(&pose, &base);
        let b = SescModel::new(ModelKind::Reduced, true).centre_of_mass(&pose, &with);
        assert!((b - a - Vector3::new(0.005, -0.01, 0.0)).norm() < 1e-15);
    }
}
