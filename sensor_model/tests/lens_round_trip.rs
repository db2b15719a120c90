//! Property tests of the lens model on the Azure Kinect's reference lenses: projection and unprojection invert
//! each other inside the valid metric radius, for every depth mode and the colour camera.

use proptest::prelude::*;

use sensor_model::{DepthMode, DeviceCalibration, RationalLens};

/// The reference lenses: the depth lens of every mode, then the 720p colour lens.
fn reference_lenses() -> Vec<RationalLens> {
    let mut lenses: Vec<RationalLens> =
        DepthMode::ALL.iter().map(|&m| DeviceCalibration::reference_for_mode(m).depth_lens).collect();
    lenses.push(DeviceCalibration::reference().color_lens);
    lenses
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// A camera-frame point inside the metric radius projects, and its pixel unprojects back onto the
    /// point's ray: `z · unproject(project(p)) = p` within 1e-9 m at depths up to 6 m.
    #[test]
    fn point_project_unproject_round_trip(
        lens_index in 0usize..5,
        radius_fraction in 0.0f64..0.999,
        angle in 0.0f64..std::f64::consts::TAU,
        z in 0.05f64..6.0,
    ) {
        let lens = reference_lenses()[lens_index];
        let r = radius_fraction * lens.max_radius;
        let (x, y) = (r * angle.cos(), r * angle.sin());
        let p = [x * z, y * z, z];
        let uv = lens.project(p);
        prop_assert!(uv.is_some(), "project({p:?}) failed");
        let uv = uv.unwrap_or_default();
        let xy = lens.unproject(uv[0], uv[1]);
        prop_assert!(xy.is_some(), "unproject({uv:?}) failed for xy ({x}, {y})");
        let xy = xy.unwrap_or_default();
        let back = [xy[0] * z, xy[1] * z, z];
        let err = ((back[0] - p[0]).powi(2) + (back[1] - p[1]).powi(2)).sqrt();
        prop_assert!(err < 1e-9, "round trip error {err} m: xy ({x}, {y}) -> uv {uv:?} -> xy {xy:?}");
    }

    /// Any pixel position inside the image (sub-pixel, edges included) unprojects — wide-mode corners beyond
    /// the metric radius excepted — and projects back to itself within 1e-6 px.
    #[test]
    fn pixel_unproject_project_round_trip(
        lens_index in 0usize..5,
        fu in 0.0f64..1.0,
        fv in 0.0f64..1.0,
    ) {
        let lens = reference_lenses()[lens_index];
        let u = -0.5 + fu * f64::from(lens.width);
        let v = -0.5 + fv * f64::from(lens.height);
        let Some(xy) = lens.unproject(u, v) else {
            // Only the wide modes' corners lie beyond the metric radius (the SDK marks them invalid):
            // the narrow modes and the colour camera must unproject everywhere, and a wide-mode pixel
            // may fail only when it lies farther out than the image of the valid circle in its direction.
            let wide = matches!(DepthMode::ALL.get(lens_index), Some(DepthMode::WfovBinned | DepthMode::WfovUnbinned));
            prop_assert!(wide, "unproject({u}, {v}) failed on a {}×{} lens", lens.width, lens.height);
            let (du, dv) = ((u - lens.cx) / lens.fx, (v - lens.cy) / lens.fy);
            let n = du.hypot(dv);
            let edge_r = 0.99 * lens.max_radius;
            let edge = lens.project([edge_r * du / n, edge_r * dv / n, 1.0]);
            prop_assert!(edge.is_some());
            let edge = edge.unwrap_or_default();
            let pixel_dist = (u - lens.cx).hypot(v - lens.cy);
            let edge_dist = (edge[0] - lens.cx).hypot(edge[1] - lens.cy);
            prop_assert!(pixel_dist > edge_dist, "({u}, {v}) is inside the valid circle ({pixel_dist} px vs {edge_dist} px) but does not unproject");
            return Ok(());
        };
        let uv = lens.project([xy[0], xy[1], 1.0]);
        prop_assert!(uv.is_some(), "project back of {xy:?} failed");
        let uv = uv.unwrap_or_default();
        let err = (uv[0] - u).abs().max((uv[1] - v).abs());
        prop_assert!(err < 1e-6, "({u}, {v}) -> {xy:?} -> {uv:?}: {err} px");
    }

    /// For a random pinhole lens, projection is the affine pixel map and unprojection inverts it to 1e-12.
    #[test]
    fn pinhole_round_trip(
        fx in 50.0f64..2000.0,
        fy in 50.0f64..2000.0,
        cx in 0.0f64..1000.0,
        cy in 0.0f64..1000.0,
        x in -1.0f64..1.0,
        y in -1.0f64..1.0,
    ) {
        let lens = RationalLens::pinhole(1024, 1024, fx, fy, cx, cy, 1.5);
        let uv = lens.project([x, y, 1.0]);
        prop_assert!(uv.is_some());
        let uv = uv.unwrap_or_default();
        prop_assert!((uv[0] - (fx * x + cx)).abs() < 1e-9 && (uv[1] - (fy * y + cy)).abs() < 1e-9);
        let xy = lens.unproject(uv[0], uv[1]);
        prop_assert!(xy.is_some());
        let xy = xy.unwrap_or_default();
        prop_assert!((xy[0] - x).abs() < 1e-12 && (xy[1] - y).abs() < 1e-12, "{xy:?} vs ({x}, {y})");
    }
}
