//! The colour camera's shading model: Lambertian albedo under a sky (ambient) term plus direct sun with cast
//! shadows, in linear light, encoded back to sRGB.
//!
//! `linear = albedo_linear · (A + (1 − A)·max(0, n·s)·visible)` with `A` = [`SKY_AMBIENT_FRACTION`]: full light
//! (sun overhead a surface, not shadowed) reproduces the albedo exactly, and a fully shaded surface still gets
//! half of it, so shaded ripe fruit reads red.

/// Share of full light that reaches a surface from the sky alone (shaded or facing away from the sun).
pub const SKY_AMBIENT_FRACTION: f32 = 0.5;
/// sRGB colour of pixels whose ray hits nothing (a hazy sky).
pub const SKY_SRGB: [u8; 3] = [182, 206, 232];
/// Offset of shadow-ray origins along the surface normal, metres (avoids self-intersection in f32).
pub const SHADOW_RAY_OFFSET_M: f32 = 2e-4;
/// How far shadow rays look for an occluder, metres.
pub const SHADOW_RAY_LENGTH_M: f32 = 200.0;

/// sRGB 8-bit value → linear light in [0, 1] (IEC 61966-2-1).
pub fn srgb_to_linear(value: u8) -> f32 {
    let c = f32::from(value) / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear light in [0, 1] → sRGB in [0, 255] (not rounded).
pub fn linear_to_srgb(linear: f32) -> f32 {
    let l = linear.clamp(0.0, 1.0);
    let c = if l <= 0.003_130_8 { l * 12.92 } else { 1.055 * l.powf(1.0 / 2.4) - 0.055 };
    c * 255.0
}

/// The light factor `A + (1 − A)·sun` for a sun term `sun = max(0, n·s)·visible` in [0, 1].
pub fn light_factor(sun_term: f32) -> f32 {
    SKY_AMBIENT_FRACTION + (1.0 - SKY_AMBIENT_FRACTION) * sun_term.clamp(0.0, 1.0)
}

/// Shaded sRGB (0–255, unrounded) of a surface with sRGB albedo `albedo_srgb` and sun term `sun_term`.
pub fn shade_srgb(albedo_srgb: [u8; 3], sun_term: f32) -> [f32; 3] {
    shade_linear(albedo_srgb.map(srgb_to_linear), sun_term)
}

/// [`shade_srgb`] of an albedo already in linear light (`srgb_to_linear` of each channel), so a renderer can
/// linearise each material once rather than once per pixel (the same numbers).
pub fn shade_linear(albedo_linear: [f32; 3], sun_term: f32) -> [f32; 3] {
    let light = light_factor(sun_term);
    albedo_linear.map(|c| linear_to_srgb(c * light))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_round_trips_and_full_light_keeps_the_albedo() {
        for v in 0..=255u8 {
            assert!((linear_to_srgb(srgb_to_linear(v)) - f32::from(v)).abs() < 0.01);
        }
        let red = [170u8, 30, 40];
        let lit = shade_srgb(red, 1.0);
        assert!((lit[0] - 170.0).abs() < 0.01);
        let shaded = shade_srgb(red, 0.0);
        assert!(shaded[0] > 110.0 && shaded[0] > 3.0 * shaded[1], "shaded red {shaded:?}");
    }
}
