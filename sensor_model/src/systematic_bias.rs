//! A device's systematic depth error: a smooth, fixed per-pixel bias field that every frame of that device
//! shares (the spec's "systematic error", the temporal mean minus the true depth).
//!
//! ```text
//! bias(u, v, z) = c + t_u·u + t_v·v + s·u·v + q·(u² + v²)/2 + k·z
//! ```
//!
//! with `(u, v) ∈ (−1, 1)²` the normalised image coordinates of the pixel centre and `z` the measured depth in
//! metres. Each image term is at most 1 in magnitude over the image, so `|bias| ≤ |c| + |t_u| + |t_v| + |s| +
//! |q| + |k|·z`. [`SystematicBias::sample`] draws the coefficients from a device seed within
//! [`MAX_IMAGE_BIAS_M`] (10 mm) and [`MAX_RANGE_BIAS_REL`] (0.08 %) \[est\], inside the specification's
//! bound of 11 mm + 0.1 % of distance \[spec\]. The reference device (no seed) is the ideal one,
//! [`SystematicBias::ZERO`], so the other error terms can be validated alone.

use serde::{Deserialize, Serialize};

use crate::noise::{stream_id, CounterRng};

/// The specification's systematic-error bound: constant part, metres \[spec\].
pub const SPEC_SYSTEMATIC_ERROR_M: f64 = 0.011;
/// The specification's systematic-error bound: part proportional to distance (0.1 %) \[spec\].
pub const SPEC_SYSTEMATIC_ERROR_REL: f64 = 0.001;

/// Largest constant offset a sampled device gets, metres \[est\].
pub const MAX_CONSTANT_BIAS_M: f64 = 0.004;
/// Largest linear tilt per image axis (bias at the image border), metres \[est\].
pub const MAX_TILT_BIAS_M: f64 = 0.0015;
/// Largest saddle term `s·u·v` (bias in the image corners), metres \[est\].
pub const MAX_SADDLE_BIAS_M: f64 = 0.001;
/// Largest radial term `q·(u² + v²)/2` (bias in the image corners), metres \[est\].
pub const MAX_RADIAL_BIAS_M: f64 = 0.002;
/// Bound of the image-dependent part of a sampled device's bias (sum of the terms' bounds), metres: 10 mm.
pub const MAX_IMAGE_BIAS_M: f64 = MAX_CONSTANT_BIAS_M + 2.0 * MAX_TILT_BIAS_M + MAX_SADDLE_BIAS_M + MAX_RADIAL_BIAS_M;
/// Largest range-proportional bias of a sampled device, per metre of depth: 0.08 % \[est\].
pub const MAX_RANGE_BIAS_REL: f64 = 0.0008;

// Every sampled device stays inside the spec's bound by construction (checked at compile time).
const _: () = assert!(MAX_IMAGE_BIAS_M < SPEC_SYSTEMATIC_ERROR_M && MAX_RANGE_BIAS_REL < SPEC_SYSTEMATIC_ERROR_REL);

/// One device's smooth systematic depth bias field (see the module doc); all coefficients in metres except
/// the dimensionless `range_rel`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SystematicBias {
    /// `c`: constant offset, metres.
    pub constant_m: f64,
    /// `(t_u, t_v)`: linear tilt along the image's u (right) and v (down) axes, metres at the border.
    pub tilt_m: [f64; 2],
    /// `s`: saddle term `s·u·v`, metres in the corners.
    pub saddle_m: f64,
    /// `q`: radial term `q·(u² + v²)/2`, metres in the corners.
    pub radial_m: f64,
    /// `k`: bias per metre of depth (dimensionless; 0.001 = 0.1 %).
    pub range_rel: f64,
}

impl SystematicBias {
    /// The ideal device: no systematic error (the reference device's field).
    pub const ZERO: SystematicBias =
        SystematicBias { constant_m: 0.0, tilt_m: [0.0; 2], saddle_m: 0.0, radial_m: 0.0, range_rel: 0.0 };

    /// The field of the device with seed `device_seed`: each coefficient uniform within its bound
    /// ([`MAX_CONSTANT_BIAS_M`], …, [`MAX_RANGE_BIAS_REL`]), drawn from the seed's own stream, so the same seed
    /// always gives the same device.
    ///
    /// ```
    /// use sensor_model::systematic_bias::SystematicBias;
    /// let device = SystematicBias::sample(7);
    /// assert_eq!(device, SystematicBias::sample(7));
    /// assert!(device.bound_m(3.86) < 0.011 + 0.001 * 3.86);
    /// ```
    #[must_use]
    pub fn sample(device_seed: u64) -> Self {
        let rng = CounterRng::new(device_seed, stream_id("sensor_model/systematic_bias"), 0);
        let symmetric = |draw: u32, bound: f64| bound * (2.0 * rng.uniform(0, draw) - 1.0);
        Self {
            constant_m: symmetric(0, MAX_CONSTANT_BIAS_M),
            tilt_m: [symmetric(1, MAX_TILT_BIAS_M), symmetric(2, MAX_TILT_BIAS_M)],
            saddle_m: symmetric(3, MAX_SADDLE_BIAS_M),
            radial_m: symmetric(4, MAX_RADIAL_BIAS_M),
            range_rel: symmetric(5, MAX_RANGE_BIAS_REL),
        }
    }

    /// Whether this is the ideal device (every coefficient zero).
    pub fn is_zero(&self) -> bool {
        *self == Self::ZERO
    }

    /// The bias at normalised image coordinates `image_uv` (`(−1, 1)²`, see [`normalised_image_uv`]) and depth
    /// `z_m` (metres), metres (positive: the device reads farther than true).
    #[inline]
    pub fn bias_m(&self, image_uv: [f64; 2], z_m: f64) -> f64 {
        self.image_bias_m(image_uv) + self.range_rel * z_m
    }

    /// The depth-independent part of [`Self::bias_m`], metres.
    #[inline]
    pub fn image_bias_m(&self, [u, v]: [f64; 2]) -> f64 {
        self.constant_m
            + self.tilt_m[0] * u
            + self.tilt_m[1] * v
            + self.saddle_m * u * v
            + self.radial_m * 0.5 * (u * u + v * v)
    }

    /// An upper bound of `|bias|` over the whole image at depth `z_m`, metres.
    pub fn bound_m(&self, z_m: f64) -> f64 {
        self.constant_m.abs()
            + self.tilt_m[0].abs()
            + self.tilt_m[1].abs()
            + self.saddle_m.abs()
            + self.radial_m.abs()
            + self.range_rel.abs() * z_m.abs()
    }
}

/// Normalised image coordinates `(u, v) ∈ (−1, 1)²` of the centre of pixel `(i, j)` in a `width × height`
/// image (−1 and 1 are the outer pixel edges).
#[inline]
pub fn normalised_image_uv(i: usize, j: usize, width: usize, height: usize) -> [f64; 2] {
    let norm = |k: usize, n: usize| (2.0 * k as f64 + 1.0) / n.max(1) as f64 - 1.0;
    [norm(i, width), norm(j, height)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampled_devices_stay_inside_the_spec_bound_over_the_operating_range() {
        let (w, h) = (640, 576);
        let mut worst_share = 0.0f64;
        for seed in 0..50u64 {
            let device = SystematicBias::sample(seed);
            for z_m in [0.5, 1.0, 2.0, 3.0, 3.86] {
                let bound = SPEC_SYSTEMATIC_ERROR_M + SPEC_SYSTEMATIC_ERROR_REL * z_m;
                assert!(device.bound_m(z_m) < bound, "seed {seed} z {z_m}: bound {}", device.bound_m(z_m));
                // The image corners and centre, where the terms peak, and a coarse grid in between.
                for j in (0..h).step_by(47).chain([h - 1]) {
                    for i in (0..w).step_by(53).chain([w - 1]) {
                        let b = device.bias_m(normalised_image_uv(i, j, w, h), z_m);
                        assert!(b.abs() <= device.bound_m(z_m) + 1e-12, "seed {seed} ({i}, {j}) z {z_m}: {b}");
                        worst_share = worst_share.max(b.abs() / bound);
                    }
                }
            }
        }
        // The fields use a good part of the budget (not all zero).
        assert!(worst_share > 0.3 && worst_share < 1.0, "worst |bias| / bound {worst_share}");
    }

    #[test]
    fn same_seed_same_field_and_seeds_differ() {
        assert_eq!(SystematicBias::sample(11), SystematicBias::sample(11));
        let fields: Vec<SystematicBias> = (0..50).map(SystematicBias::sample).collect();
        for (a, fa) in fields.iter().enumerate() {
            for fb in &fields[a + 1..] {
                assert_ne!(fa, fb);
            }
        }
        let centre = [0.0, 0.0];
        let mean = fields.iter().map(|f| f.bias_m(centre, 1.0)).sum::<f64>() / fields.len() as f64;
        assert!(mean.abs() < 0.002, "devices are centred on the truth: mean {mean}");
        assert!(SystematicBias::ZERO.is_zero() && !fields[0].is_zero());
        assert_eq!(SystematicBias::ZERO.bias_m([0.9, -0.9], 3.0), 0.0);
    }

    #[test]
    fn normalised_coordinates_span_the_image_symmetrically() {
        assert_eq!(normalised_image_uv(0, 0, 4, 2), [-0.75, -0.5]);
        assert_eq!(normalised_image_uv(3, 1, 4, 2), [0.75, 0.5]);
        assert_eq!(normalised_image_uv(0, 0, 0, 0), [0.0, 0.0]); // degenerate size: no panic
    }
}
