//! The simulated subject's body: nine rigid segments, their masses and centres of mass, the true
//! SESC parameters (paper eqs. 3–11), forward kinematics and the direct mass-weighted centre of mass.

use nalgebra::{Matrix3, Vector3};
use rand::Rng;

use crate::recording::{Joint, Sex};

use super::rng::stream_rng;

pub(crate) type V3 = Vector3<f64>;

/// Number of canonical joints the simulator produces (the first 15 of [`Joint::ALL`]).
pub(crate) const N_JOINTS: usize = 15;

pub(crate) const HEAD: usize = Joint::Head as usize;
pub(crate) const NECK: usize = Joint::Neck as usize;
pub(crate) const TORSO: usize = Joint::Torso as usize;
pub(crate) const L_SHOULDER: usize = Joint::LeftShoulder as usize;
pub(crate) const L_ELBOW: usize = Joint::LeftElbow as usize;
pub(crate) const L_HAND: usize = Joint::LeftHand as usize;
pub(crate) const R_SHOULDER: usize = Joint::RightShoulder as usize;
pub(crate) const R_ELBOW: usize = Joint::RightElbow as usize;
pub(crate) const R_HAND: usize = Joint::RightHand as usize;
pub(crate) const L_HIP: usize = Joint::LeftHip as usize;
pub(crate) const L_KNEE: usize = Joint::LeftKnee as usize;
pub(crate) const L_FOOT: usize = Joint::LeftFoot as usize;
pub(crate) const R_HIP: usize = Joint::RightHip as usize;
pub(crate) const R_KNEE: usize = Joint::RightKnee as usize;
pub(crate) const R_FOOT: usize = Joint::RightFoot as usize;

/// Joints rigidly fixed in the torso.
pub(crate) const TORSO_JOINTS: [usize; 7] =
    [HEAD, NECK, TORSO, L_SHOULDER, R_SHOULDER, L_HIP, R_HIP];

/// Subject stream of `subject_seed` that draws the body.
const BODY_STREAM: u64 = 1;

/// Literature (Winter) segment mass fractions: trunk+head+neck, upper arm, forearm+hand, thigh,
/// shank+foot.
pub(crate) const WINTER_MASS: [f64; 5] = [0.578, 0.028, 0.022, 0.100, 0.061];
/// Literature (Winter) centres of mass as fractions of the segment from its proximal joint (the
/// trunk's along hip centre → shoulder centre).
pub(crate) const WINTER_COM: [f64; 5] = [0.66, 0.436, 0.682, 0.433, 0.606];

/// The subject's fixed geometry and mass distribution. Left and right are symmetric.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Body {
    pub height: f64,
    pub mass: f64,
    pub sex: Sex,
    pub birth_year: i64,
    pub upper_arm: f64,
    pub forearm: f64,
    pub thigh: f64,
    pub shank: f64,
    /// Hip centre → shoulder centre.
    pub trunk: f64,
    pub hip_width: f64,
    pub shoulder_width: f64,
    /// Height of the foot joint above the board's top surface when the foot is on the board.
    pub foot_height: f64,
    /// Masses (kg): torso (with head, neck, pelvis), and per side upper arm, forearm+hand,
    /// thigh, shank+foot.
    pub m_torso: f64,
    pub m_upper_arm: f64,
    pub m_forearm: f64,
    pub m_thigh: f64,
    pub m_shank: f64,
    /// Centre-of-mass fractions along the limb segments, from the proximal joint.
    pub f_upper_arm: f64,
    pub f_forearm: f64,
    pub f_thigh: f64,
    pub f_shank: f64,
    /// Trunk CoM height as a fraction of hip centre → shoulder centre.
    pub f_torso: f64,
    /// Torso CoM in the torso frame (origin hip centre, x right, y anterior, z up).
    pub torso_com: V3,
    /// Torso joints in the torso frame, indexed by joint index (only [`TORSO_JOINTS`] are set).
    pub torso_local: [V3; N_JOINTS],
}

fn u(rng: &mut impl Rng, lo: f64, hi: f64) -> f64 {
    rng.random_range(lo..hi)
}

impl Body {
    /// The subject of `subject_seed`: height 1.50–1.95 m, BMI 19–31 (mass clamped to 50–110 kg),
    /// segment lengths from height ratios × U(0.95, 1.05), Winter's mass fractions × U(0.8, 1.2)
    /// renormalised, Winter's CoM fractions × U(0.9, 1.1), torso CoM 1–4 cm anterior.
    pub fn generate(subject_seed: u64) -> Body {
        let mut rng = stream_rng(subject_seed, BODY_STREAM);
        let height = u(&mut rng, 1.50, 1.95);
        let sex = if rng.random_bool(0.5) {
            Sex::Female
        } else {
            Sex::Male
        };
        let bmi = u(&mut rng, 19.0, 31.0);
        let mass = (bmi * height * height).clamp(50.0, 110.0);
        let birth_year = rng.random_range(1940..2006);
        let mut f = || u(&mut rng, 0.95, 1.05);
        let (hip_ratio, shoulder_ratio) = match sex {
            Sex::Female => (0.115, 0.190),
            Sex::Male => (0.105, 0.205),
        };
        let upper_arm = 0.186 * height * f();
        let forearm = 0.160 * height * f();
        let thigh = 0.245 * height * f();
        let shank = 0.246 * height * f();
        let trunk = 0.290 * height * f();
        let hip_width = hip_ratio * height * f();
        let shoulder_width = shoulder_ratio * height * f();
        let foot_height = 0.045 * height * f();
        let neck_up = 0.030 * height * f();
        let head_up = 0.115 * height * f();

        let mut w = [0.0; 5];
        for (wi, lit) in w.iter_mut().zip(WINTER_MASS) {
            *wi = lit * u(&mut rng, 0.8, 1.2);
        }
        let total = w[0] + 2.0 * (w[1] + w[2] + w[3] + w[4]);
        for wi in &mut w {
            *wi /= total;
        }
        let mut c = [0.0; 5];
        for (ci, lit) in c.iter_mut().zip(WINTER_COM) {
            *ci = lit * u(&mut rng, 0.9, 1.1);
        }
        let anterior = u(&mut rng, 0.01, 0.04);
        let head_anterior = u(&mut rng, 0.0, 0.03);
        let torso_joint_frac = u(&mut rng, 0.40, 0.50);

        let mut torso_local = [V3::zeros(); N_JOINTS];
        torso_local[L_HIP] = V3::new(-hip_width / 2.0, 0.0, 0.0);
        torso_local[R_HIP] = V3::new(hip_width / 2.0, 0.0, 0.0);
        torso_local[L_SHOULDER] = V3::new(-shoulder_width / 2.0, 0.0, trunk);
        torso_local[R_SHOULDER] = V3::new(shoulder_width / 2.0, 0.0, trunk);
        torso_local[NECK] = V3::new(0.0, 0.3 * head_anterior, trunk + neck_up);
        torso_local[HEAD] = V3::new(0.0, head_anterior, trunk + head_up);
        torso_local[TORSO] = V3::new(0.0, 0.0, torso_joint_frac * trunk);

        Body {
            height,
            mass,
            sex,
            birth_year,
            upper_arm,
            forearm,
            thigh,
            shank,
            trunk,
            hip_width,
            shoulder_width,
            foot_height,
            m_torso: w[0] * mass,
            m_upper_arm: w[1] * mass,
            m_forearm: w[2] * mass,
            m_thigh: w[3] * mass,
            m_shank: w[4] * mass,
            f_torso: c[0],
            f_upper_arm: c[1],
            f_forearm: c[2],
            f_thigh: c[3],
            f_shank: c[4],
            torso_com: V3::new(0.0, anterior, c[0] * trunk),
            torso_local,
        }
    }

    /// Leg length hip → foot joint, straight.
    pub fn leg(&self) -> f64 {
        self.thigh + self.shank
    }

    /// True reduced parameters (r1x, r1y, r1z, r2, r3, r6, r7), metres (paper eqs. 3–11).
    pub fn reduced_parameters(&self) -> [f64; 7] {
        let m = self.mass;
        // The torso frame as the SESC defines it from the joints, in the body's own torso frame.
        let (d1, a1) = torso_frame(&self.torso_local);
        let s = self.torso_local[L_SHOULDER] + self.torso_local[R_SHOULDER];
        let h = self.torso_local[L_HIP] + self.torso_local[R_HIP];
        let m_arm = self.m_upper_arm + self.m_forearm;
        let m_leg = self.m_thigh + self.m_shank;
        // Σ m_i p_i / M about the root origin, for the points fixed in the torso.
        let sum = (self.torso_com * self.m_torso + s * m_arm + h * m_leg) / m
            - d1 * (self.m_torso + 2.0 * m_arm + 2.0 * m_leg) / m;
        let r1 = a1.transpose() * sum;
        let r2 = (self.m_upper_arm * self.f_upper_arm * self.upper_arm
            + self.m_forearm * self.upper_arm)
            / m;
        let r3 = self.m_forearm * self.f_forearm * self.forearm / m;
        let r6 = (self.m_thigh * self.f_thigh * self.thigh + self.m_shank * self.thigh) / m;
        let r7 = self.m_shank * self.f_shank * self.shank / m;
        [r1.x, r1.y, r1.z, r2, r3, r6, r7]
    }

    /// True per-side parameters (r1x, r1y, r1z, r2L, r2R, r3L, r3R, r6L, r6R, r7L, r7R).
    pub fn per_side_parameters(&self) -> [f64; 11] {
        let r = self.reduced_parameters();
        [
            r[0], r[1], r[2], r[3], r[3], r[4], r[4], r[5], r[5], r[6], r[6],
        ]
    }

    /// The whole-body CoM as the direct mass-weighted sum of the nine segments' CoMs.
    /// `torso_rot` maps the body's torso frame to the board frame, `joints` are in the board frame.
    pub fn direct_com(&self, joints: &[V3; N_JOINTS], torso_rot: &Matrix3<f64>) -> V3 {
        let d1 = (joints[L_HIP] + joints[R_HIP]) / 2.0;
        let mut sum = (d1 + torso_rot * self.torso_com) * self.m_torso;
        // A limb segment's CoM lies on its joint line at `frac` of the way from the proximal joint.
        let seg = |a: usize, b: usize, frac: f64, m: f64| -> V3 {
            (joints[a] + (joints[b] - joints[a]) * frac) * m
        };
        for (s, e, h) in [(L_SHOULDER, L_ELBOW, L_HAND), (R_SHOULDER, R_ELBOW, R_HAND)] {
            sum += seg(s, e, self.f_upper_arm, self.m_upper_arm);
            sum += seg(e, h, self.f_forearm, self.m_forearm);
        }
        for (hp, kn, ft) in [(L_HIP, L_KNEE, L_FOOT), (R_HIP, R_KNEE, R_FOOT)] {
            sum += seg(hp, kn, self.f_thigh, self.m_thigh);
            sum += seg(kn, ft, self.f_shank, self.m_shank);
        }
        sum / self.mass
    }
}

/// The SESC root: `d1` (mean of the hips) and `A1` (columns x, y, z), from joint positions, as
/// `docs/spec/sesc-model.md` defines them.
pub(crate) fn torso_frame(j: &[V3; N_JOINTS]) -> (V3, Matrix3<f64>) {
    let d1 = (j[L_HIP] + j[R_HIP]) / 2.0;
    let x = ((j[R_SHOULDER] - j[L_SHOULDER]) + (j[R_HIP] - j[L_HIP])).normalize();
    let up = (j[L_SHOULDER] + j[R_SHOULDER]) / 2.0 - d1;
    let z = (up - x * x.dot(&up)).normalize();
    let y = z.cross(&x);
    (d1, Matrix3::from_columns(&[x, y, z]))
}

/// The reduced SESC: `C = d1 + A1·r1 + r2(u_uaL+u_uaR) + r3(u_faL+u_faR) + r6(u_thL+u_thR) +
/// r7(u_shL+u_shR)`, everything computed from the joints.
pub(crate) fn sesc_reduced(r: &[f64; 7], j: &[V3; N_JOINTS]) -> V3 {
    let p = [
        r[0], r[1], r[2], r[3], r[3], r[4], r[4], r[5], r[5], r[6], r[6],
    ];
    sesc_per_side(&p, j)
}

/// The per-side SESC (r1x, r1y, r1z, r2L, r2R, r3L, r3R, r6L, r6R, r7L, r7R).
pub(crate) fn sesc_per_side(r: &[f64; 11], j: &[V3; N_JOINTS]) -> V3 {
    let (d1, a1) = torso_frame(j);
    let dir = |a: usize, b: usize| (j[b] - j[a]).normalize();
    d1 + a1 * V3::new(r[0], r[1], r[2])
        + dir(L_SHOULDER, L_ELBOW) * r[3]
        + dir(R_SHOULDER, R_ELBOW) * r[4]
        + dir(L_ELBOW, L_HAND) * r[5]
        + dir(R_ELBOW, R_HAND) * r[6]
        + dir(L_HIP, L_KNEE) * r[7]
        + dir(R_HIP, R_KNEE) * r[8]
        + dir(L_KNEE, L_FOOT) * r[9]
        + dir(R_KNEE, R_FOOT) * r[10]
}

/// Rotation about the board x axis.
pub(crate) fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// Rotation about the board y axis.
pub(crate) fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// Rotation about the board z axis.
pub(crate) fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Two-link inverse kinematics: the knee of a leg from `hip` toward `target`, bending so that the
/// knee lies on the side of `hint`. Returns (knee, foot); the foot is exactly `shank` from the
/// knee and equals `target` whenever the target is within reach.
pub(crate) fn two_link_ik(hip: V3, target: V3, thigh: f64, shank: f64, hint: V3) -> (V3, V3) {
    let v = target - hip;
    let dist = v.norm();
    let e = v / dist;
    let d = dist.clamp((thigh - shank).abs() + 1e-6, thigh + shank - 1e-9);
    let cos_a = ((thigh * thigh + d * d - shank * shank) / (2.0 * thigh * d)).clamp(-1.0, 1.0);
    let sin_a = (1.0 - cos_a * cos_a).max(0.0).sqrt();
    let n = (hint - e * hint.dot(&e)).normalize();
    let knee = hip + (e * cos_a + n * sin_a) * thigh;
    let foot = knee + (target - knee).normalize() * shank;
    (knee, foot)
}
