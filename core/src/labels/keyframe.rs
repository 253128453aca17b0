//! Which frames' 2D labels are fused. The paper runs its 2D CNN on keyframes without saying how
//! they are chosen; SemanticFusion runs it every 10 frames. Default: every 10th frame, or
//! sooner once the camera has moved 0.3 m or turned 20° since the last keyframe.

use crate::camera::Pose;

/// Keyframe selection: every `every_n_frames` frames, or earlier after enough camera motion.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyframePolicy {
    /// A keyframe at least this often (1 = every frame).
    pub every_n_frames: u32,
    /// Or when the camera moved this far since the last keyframe, metres (∞ disables).
    pub min_translation_m: f32,
    /// Or when it turned this much since the last keyframe, radians (∞ disables).
    pub min_rotation_rad: f32,
}

impl Default for KeyframePolicy {
    fn default() -> Self {
        KeyframePolicy {
            every_n_frames: 10,
            min_translation_m: 0.3,
            min_rotation_rad: 20f32.to_radians(),
        }
    }
}

/// Running state of the policy over a stream.
#[derive(Debug, Clone, Default)]
pub struct KeyframeSelector {
    last: Option<(u32, Pose)>,
    frame: u32,
}

impl KeyframeSelector {
    /// Decides whether the next frame (with pose `T_W_C`) is a keyframe; the first one always is.
    pub fn next_frame(&mut self, policy: &KeyframePolicy, T_W_C: &Pose) -> bool {
        let frame = self.frame;
        self.frame = self.frame.wrapping_add(1);
        let key = match &self.last {
            None => true,
            Some((last_frame, last_pose)) => {
                let delta = last_pose.inverse() * T_W_C;
                frame.wrapping_sub(*last_frame) >= policy.every_n_frames.max(1)
                    || delta.translation.vector.norm() >= policy.min_translation_m
                    || delta.rotation.angle() >= policy.min_rotation_rad
            }
        };
        if key {
            self.last = Some((frame, *T_W_C));
        }
        key
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn every_n_frames_and_motion_trigger_keyframes() {
        let policy = KeyframePolicy::default();
        let mut s = KeyframeSelector::default();
        let still = Pose::identity();
        let picks: Vec<bool> = (0..21).map(|_| s.next_frame(&policy, &still)).collect();
        let keyframes: Vec<usize> = (0..21).filter(|&i| picks[i]).collect();
        assert_eq!(keyframes, vec![0, 10, 20]);

        let mut s = KeyframeSelector::default();
        assert!(s.next_frame(&policy, &still));
        let moved = Pose::from_parts(
            Translation3::new(0.31, 0.0, 0.0),
            UnitQuaternion::identity(),
        );
        assert!(s.next_frame(&policy, &moved), "0.31 m of motion");
        let turned = Pose::from_parts(
            Translation3::new(0.31, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.36),
        );
        assert!(s.next_frame(&policy, &turned), "0.36 rad of rotation");
        assert!(
            !s.next_frame(&policy, &turned),
            "no motion since the last keyframe"
        );
    }
}
