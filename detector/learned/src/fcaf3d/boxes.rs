//! Axis-aligned 3D boxes (centre + full sizes, metres) and their IoU: the ground-truth and predicted boxes of
//! the detector.

use serde::{Deserialize, Serialize};

/// An axis-aligned box: centre and full sizes (not half-extents), metres, in the cloud's frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    /// Centre, metres.
    pub center_m: [f32; 3],
    /// Full sizes along x, y, z, metres (≥ 0).
    pub size_m: [f32; 3],
}

impl Aabb {
    /// The box from its minimum and maximum corners, metres.
    #[must_use]
    pub fn from_min_max(min: [f32; 3], max: [f32; 3]) -> Self {
        Self {
            center_m: [0, 1, 2].map(|i| 0.5 * (min[i] + max[i])),
            size_m: [0, 1, 2].map(|i| (max[i] - min[i]).max(0.0)),
        }
    }

    /// The minimum corner, metres.
    pub fn min(&self) -> [f32; 3] {
        [0, 1, 2].map(|i| self.center_m[i] - 0.5 * self.size_m[i])
    }

    /// The maximum corner, metres.
    pub fn max(&self) -> [f32; 3] {
        [0, 1, 2].map(|i| self.center_m[i] + 0.5 * self.size_m[i])
    }

    /// Volume, m³.
    pub fn volume(&self) -> f32 {
        self.size_m.iter().product()
    }

    /// Distances from `p` (metres) to the six faces, `[x−, x+, y−, y+, z−, z+]`: `p − min` and `max − p` per
    /// axis; all positive exactly when `p` lies strictly inside.
    pub fn face_distances(&self, p: [f32; 3]) -> [f32; 6] {
        let (lo, hi) = (self.min(), self.max());
        [p[0] - lo[0], hi[0] - p[0], p[1] - lo[1], hi[1] - p[1], p[2] - lo[2], hi[2] - p[2]]
    }

    /// Whether `p` lies strictly inside (FCAF3D's candidate rule).
    pub fn contains_strictly(&self, p: [f32; 3]) -> bool {
        self.face_distances(p).iter().all(|&d| d > 0.0)
    }

    /// Axis-aligned 3D IoU with `other` (0 when disjoint or both empty).
    pub fn iou(&self, other: &Aabb) -> f32 {
        let (a0, a1, b0, b1) = (self.min(), self.max(), other.min(), other.max());
        let inter: f32 = (0..3).map(|i| (a1[i].min(b1[i]) - a0[i].max(b0[i])).max(0.0)).product();
        let union = self.volume() + other.volume() - inter;
        if union > 0.0 {
            inter / union
        } else {
            0.0
        }
    }
}

/// FCAF3D's centerness of face distances `[x−, x+, y−, y+, z−, z+]` (all > 0): `√∏_axes min/max`, in (0, 1].
pub fn centerness(d: &[f32; 6]) -> f32 {
    let r = |a: f32, b: f32| a.min(b) / a.max(b);
    (r(d[0], d[1]) * r(d[2], d[3]) * r(d[4], d[5])).max(0.0).sqrt()
}

/// Squared distance between two points, m².
#[must_use]
pub fn distance2(p: [f32; 3], q: [f32; 3]) -> f32 {
    (0..3).map(|i| (p[i] - q[i]) * (p[i] - q[i])).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fcaf3d_box_iou_and_centerness() {
        let a = Aabb { center_m: [0.0, 0.0, 0.0], size_m: [0.02, 0.02, 0.04] };
        assert!((a.iou(&a) - 1.0).abs() < 1e-6);
        let b = Aabb { center_m: [0.01, 0.0, 0.0], ..a };
        assert!((a.iou(&b) - 1.0 / 3.0).abs() < 1e-5);
        let far = Aabb { center_m: [1.0, 0.0, 0.0], ..a };
        assert_eq!(a.iou(&far), 0.0);
        assert!(a.contains_strictly([0.0, 0.0, 0.019]) && !a.contains_strictly([0.0, 0.0, 0.02]));
        assert!((centerness(&a.face_distances([0.0; 3])) - 1.0).abs() < 1e-6);
        let c = centerness(&a.face_distances([0.005, 0.0, 0.0]));
        assert!(c > 0.0 && c < 1.0);
        let m = Aabb::from_min_max(a.min(), a.max());
        assert!((m.iou(&a) - 1.0).abs() < 1e-5);
    }
}
