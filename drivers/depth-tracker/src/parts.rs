//! The 25 body-part labels of the PCL forest (docs/tracker.md, "The forest";
//! PCL `label_common.h`). L/R are the subject's own sides in an unmirrored image.

use serde::{Deserialize, Serialize};

/// One body-part label; the discriminant is the forest's leaf value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[repr(u8)]
pub enum BodyPart {
    LeftFoot = 0,
    LeftShank = 1,
    LeftKnee = 2,
    LeftThigh = 3,
    RightFoot = 4,
    RightShank = 5,
    RightKnee = 6,
    RightThigh = 7,
    RightHip = 8,
    LeftHip = 9,
    Neck = 10,
    RightUpperArm = 11,
    RightElbow = 12,
    RightForearm = 13,
    RightHand = 14,
    LeftUpperArm = 15,
    LeftElbow = 16,
    LeftForearm = 17,
    LeftHand = 18,
    FaceLeftBottom = 19,
    FaceRightBottom = 20,
    FaceLeftTop = 21,
    FaceRightTop = 22,
    RightChest = 23,
    LeftChest = 24,
}

/// Number of labels.
pub const PART_COUNT: usize = 25;

impl BodyPart {
    pub const ALL: [BodyPart; PART_COUNT] = [
        BodyPart::LeftFoot,
        BodyPart::LeftShank,
        BodyPart::LeftKnee,
        BodyPart::LeftThigh,
        BodyPart::RightFoot,
        BodyPart::RightShank,
        BodyPart::RightKnee,
        BodyPart::RightThigh,
        BodyPart::RightHip,
        BodyPart::LeftHip,
        BodyPart::Neck,
        BodyPart::RightUpperArm,
        BodyPart::RightElbow,
        BodyPart::RightForearm,
        BodyPart::RightHand,
        BodyPart::LeftUpperArm,
        BodyPart::LeftElbow,
        BodyPart::LeftForearm,
        BodyPart::LeftHand,
        BodyPart::FaceLeftBottom,
        BodyPart::FaceRightBottom,
        BodyPart::FaceLeftTop,
        BodyPart::FaceRightTop,
        BodyPart::RightChest,
        BodyPart::LeftChest,
    ];

    /// The label for a forest leaf value; `None` outside 0..25.
    pub fn from_label(label: u8) -> Option<BodyPart> {
        BodyPart::ALL.get(label as usize).copied()
    }

    /// PCL's name (`Lfoot`, `Rchest`, ...).
    pub fn pcl_name(self) -> &'static str {
        const NAMES: [&str; PART_COUNT] = [
            "Lfoot", "Lleg", "Lknee", "Lthigh", "Rfoot", "Rleg", "Rknee", "Rthigh", "Rhips",
            "Lhips", "Neck", "Rarm", "Relbow", "Rforearm", "Rhand", "Larm", "Lelbow", "Lforearm",
            "Lhand", "FaceLB", "FaceRB", "FaceLT", "FaceRT", "Rchest", "Lchest",
        ];
        NAMES[self as usize]
    }

    /// True for the four face labels (the head).
    pub fn is_face(self) -> bool {
        matches!(
            self,
            BodyPart::FaceLeftBottom
                | BodyPart::FaceRightBottom
                | BodyPart::FaceLeftTop
                | BodyPart::FaceRightTop
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_round_trip() {
        for (i, p) in BodyPart::ALL.iter().enumerate() {
            assert_eq!(*p as usize, i);
            assert_eq!(BodyPart::from_label(i as u8), Some(*p));
        }
        assert_eq!(BodyPart::from_label(25), None);
        assert_eq!(BodyPart::RightChest.pcl_name(), "Rchest");
    }
}
