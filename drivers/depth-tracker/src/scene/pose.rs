//! The camera's pose in the board frame, from the floor and (if found) the board.

#[allow(unused_imports)]
use super::*;

/// Where to put the board frame when no board is found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlacementFallback {
    /// The origin is this far ahead of the camera, horizontally (m)...
    pub board_distance_m: f64,
    /// ...at this height above the floor (the board top, m).
    pub board_top_m: f64,
}

impl Default for PlacementFallback {
    fn default() -> Self {
        PlacementFallback {
            board_distance_m: 2.5,
            board_top_m: BOARD_TOP_M,
        }
    }
}

/// The camera's pose in the board frame (`p_board = rotation · p_camera + translation_m`) with
/// the camera's height, pitch and roll and whether the board was found: the shared
/// [`CameraPoseEstimate`] (sesc-types), which the daemon's pipeline takes as it is. Without a
/// board, x comes from the camera's +x and the origin from [`PlacementFallback`].
pub use sesc_types::CameraPoseEstimate;

/// The camera pose from the floor and (if found) the board. Board z = floor normal; board x =
/// the board's long axis, or without a board the camera's +x projected on the floor; board
/// y = z × x (toward the camera when the subject faces it). Origin: the board's top centre, or
/// a point `board_distance_m` ahead of the camera along its horizontal forward direction at the
/// board-top height.
pub fn camera_pose_in_board(
    floor: &FloorPlane,
    board: Option<&BoardFit>,
    fallback: PlacementFallback,
) -> CameraPoseEstimate {
    let z = floor.normal;
    let (x, origin) = match board {
        Some(b) => (b.x_axis, b.center_m),
        None => {
            let x = normalize(reject([1.0, 0.0, 0.0], z)).unwrap_or([1.0, 0.0, 0.0]);
            let forward = scale(cross(z, x), -1.0);
            let below = scale(z, floor.offset_m + fallback.board_top_m);
            (x, add(below, scale(forward, fallback.board_distance_m)))
        }
    };
    // re-orthogonalise x against z (the board's axis already lies in the floor)
    let x = normalize(reject(x, z)).unwrap_or([1.0, 0.0, 0.0]);
    let y = cross(z, x);
    let rotation = [x, y, z];
    let ro = [dot(x, origin), dot(y, origin), dot(z, origin)];
    let (pitch, roll) = floor.pitch_roll_degs();
    CameraPoseEstimate {
        pose: sesc_types::CameraPose {
            rotation,
            translation_m: scale(ro, -1.0),
        },
        height_above_floor_m: floor.camera_height_m(),
        pitch_degs: pitch,
        roll_degs: roll,
        board_found: board.is_some(),
    }
}
