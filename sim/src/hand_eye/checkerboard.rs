//! The calibration checkerboard: its corner geometry in the board frame and a triangle mesh of it, with
//! black and white squares and a white border, for the colour renderer.
//!
//! Board frame `board` (OpenCV's object frame): the origin is inner corner (0, 0), x runs along the
//! `inner_cols` direction, y along the `inner_rows` direction and z = x × y points *into* the board, away
//! from a camera that sees its printed face (which lies in z = 0). Inner corner (i, j) is at
//! (i·s, j·s, 0) with s the square size. Square (a, b), for a in 0..=inner_cols and b in 0..=inner_rows,
//! spans x ∈ [(a−1)·s, a·s], y ∈ [(b−1)·s, b·s] and is black when a + b is even, so the square diagonally
//! outside corner (0, 0) is black and the one outside the last corner is white when `inner_cols + inner_rows`
//! is odd: that is what lets a detector tell the board's origin from its 180°-rotated twin.
//!
//! ```
//! use sim::hand_eye::checkerboard::{default_base_from_board, Checkerboard};
//! let board = Checkerboard::default(); // 9 × 6 inner corners, 25 mm squares
//! assert_eq!(board.num_corners(), 54);
//! let mesh = board.mesh(&default_base_from_board(&board));
//! assert!(mesh.num_triangles() > 0);
//! ```

use glam::Vec3;
use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use scenes::{Material, Organ, SceneMesh};

/// sRGB albedo and 850 nm reflectance of the black squares (matte printed black).
pub const BLACK_MATERIAL: Material = Material { albedo_srgb: [24, 24, 24], nir_reflectance: 0.05 };
/// sRGB albedo and 850 nm reflectance of the white squares and border (matte white paper).
pub const WHITE_MATERIAL: Material = Material { albedo_srgb: [236, 236, 236], nir_reflectance: 0.85 };
/// The grey backing plate behind the board (catches rays through the cracks between the squares' triangles).
pub const BACKING_MATERIAL: Material = Material { albedo_srgb: [120, 120, 120], nir_reflectance: 0.4 };
/// Thickness of the board: distance of the backing plate behind the printed face, m.
pub const BOARD_THICKNESS_M: f64 = 0.004;
/// Instance id of the board's faces in its mesh.
pub const BOARD_INSTANCE: u32 = 1;

/// Centre of the board's printed pattern in the arm base frame by default, m: 0.95 m in front of the base,
/// centred, 0.40 m above the base plane — where the capture poses' stand-offs are reachable
/// ([`crate::planning::capture_poses::DEFAULT_TARGET_IN_BASE_M`] is nearby).
pub const DEFAULT_BOARD_CENTRE_IN_BASE_M: [f64; 3] = [0.95, 0.0, 0.40];

/// A planar checkerboard target.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkerboard {
    /// Inner corners along the board's x axis (default 9).
    pub inner_cols: usize,
    /// Inner corners along the board's y axis (default 6).
    pub inner_rows: usize,
    /// Side of one square, m (default 0.025).
    pub square_m: f64,
    /// Width of the white border around the squares, m (default 0.025).
    pub border_m: f64,
}

impl Default for Checkerboard {
    fn default() -> Self {
        Self { inner_cols: 9, inner_rows: 6, square_m: 0.025, border_m: 0.025 }
    }
}

impl Checkerboard {
    /// Checks the board: at least 3 inner corners each way, `inner_cols + inner_rows` odd (so the board has
    /// no 180° symmetry and its origin can be found in an image), positive finite square size, and a
    /// non-negative finite border.
    ///
    /// # Errors
    /// A message naming the first bad field.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.inner_cols < 3 || self.inner_rows < 3 {
            return Err((
                "board.inner_cols/inner_rows",
                format!("need at least 3×3 inner corners, got {}×{}", self.inner_cols, self.inner_rows),
            ));
        }
        if (self.inner_cols + self.inner_rows) % 2 == 0 {
            return Err((
                "board.inner_cols/inner_rows",
                format!(
                    "{}×{} inner corners make a board that looks the same turned by 180°; one count must be odd, \
                     the other even",
                    self.inner_cols, self.inner_rows
                ),
            ));
        }
        if !(self.square_m.is_finite() && self.square_m > 0.0) {
            return Err(("board.square_m", format!("{} is not a positive size", self.square_m)));
        }
        if !(self.border_m.is_finite() && self.border_m >= 0.0) {
            return Err(("board.border_m", format!("{} is not a non-negative width", self.border_m)));
        }
        Ok(())
    }

    /// Number of inner corners, `inner_cols · inner_rows`.
    #[must_use]
    pub fn num_corners(&self) -> usize {
        self.inner_cols * self.inner_rows
    }

    /// Inner corner (i, j) in the board frame, m.
    #[must_use]
    pub fn corner_in_board(&self, i: usize, j: usize) -> Point3<f64> {
        Point3::new(i as f64 * self.square_m, j as f64 * self.square_m, 0.0)
    }

    /// All inner corners in the board frame, row by row (j outer, i inner: OpenCV's order), m.
    #[must_use]
    pub fn corners_in_board(&self) -> Vec<Point3<f64>> {
        (0..self.inner_rows)
            .flat_map(|j| (0..self.inner_cols).map(move |i| (i, j)))
            .map(|(i, j)| self.corner_in_board(i, j))
            .collect()
    }

    /// Whether square (a, b) is black (see the module docs).
    #[must_use]
    pub fn square_is_black(a: usize, b: usize) -> bool {
        (a + b) % 2 == 0
    }

    /// Outer rectangle of the board (squares plus border) in the board frame: `(min, max)` of x and y, m.
    #[must_use]
    pub fn outline_in_board(&self) -> ([f64; 2], [f64; 2]) {
        let (s, e) = (self.square_m, self.border_m);
        let x = [-s - e, self.inner_cols as f64 * s + e];
        let y = [-s - e, self.inner_rows as f64 * s + e];
        (x, y)
    }

    /// Centre of the square pattern in the board frame, m.
    #[must_use]
    pub fn centre_in_board(&self) -> Point3<f64> {
        let s = self.square_m;
        Point3::new(0.5 * (self.inner_cols as f64 - 1.0) * s, 0.5 * (self.inner_rows as f64 - 1.0) * s, 0.0)
    }

    /// The board as a mesh in the arm base frame: one quad per square (black or white), four white border
    /// strips, and a grey backing plate [`BOARD_THICKNESS_M`] behind the printed face. Organ
    /// [`Organ::Background`], instance [`BOARD_INSTANCE`].
    #[must_use]
    pub fn mesh(&self, base_from_board: &Isometry3<f64>) -> SceneMesh {
        let mut mesh = SceneMesh::new();
        let black = mesh.add_material(BLACK_MATERIAL);
        let white = mesh.add_material(WHITE_MATERIAL);
        let backing = mesh.add_material(BACKING_MATERIAL);
        let to_base = |x: f64, y: f64, z: f64| {
            let p = base_from_board * Point3::new(x, y, z);
            Vec3::new(p.x as f32, p.y as f32, p.z as f32)
        };
        let rect = |mesh: &mut SceneMesh, [x0, x1]: [f64; 2], [y0, y1]: [f64; 2], z: f64, material: u32| {
            let v = [to_base(x0, y0, z), to_base(x1, y0, z), to_base(x1, y1, z), to_base(x0, y1, z)];
            mesh.add_part(&v, &[[0, 1, 2], [0, 2, 3]], Organ::Background, BOARD_INSTANCE, material);
        };
        let s = self.square_m;
        for b in 0..=self.inner_rows {
            for a in 0..=self.inner_cols {
                let material = if Self::square_is_black(a, b) { black } else { white };
                let x = [(a as f64 - 1.0) * s, a as f64 * s];
                let y = [(b as f64 - 1.0) * s, b as f64 * s];
                rect(&mut mesh, x, y, 0.0, material);
            }
        }
        let ([ox0, ox1], [oy0, oy1]) = self.outline_in_board();
        let (ix0, ix1) = (-s, self.inner_cols as f64 * s);
        let (iy0, iy1) = (-s, self.inner_rows as f64 * s);
        if self.border_m > 0.0 {
            rect(&mut mesh, [ox0, ox1], [oy0, iy0], 0.0, white);
            rect(&mut mesh, [ox0, ox1], [iy1, oy1], 0.0, white);
            rect(&mut mesh, [ox0, ix0], [iy0, iy1], 0.0, white);
            rect(&mut mesh, [ix1, ox1], [iy0, iy1], 0.0, white);
        }
        rect(&mut mesh, [ox0, ox1], [oy0, oy1], BOARD_THICKNESS_M, backing);
        mesh
    }
}

/// The default board pose `base_from_board`: the printed face stands vertical, facing the robot (board z =
/// +x_base, away from the robot), board x = −y_base (to the right of a camera looking along +x with the
/// image upright) and board y = −z_base (down), with the pattern centred at
/// [`DEFAULT_BOARD_CENTRE_IN_BASE_M`].
#[must_use]
pub fn default_base_from_board(board: &Checkerboard) -> Isometry3<f64> {
    let rotation = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
        -Vector3::y(),
        -Vector3::z(),
        Vector3::x(),
    ]));
    let rotation = UnitQuaternion::from_rotation_matrix(&rotation);
    let centre_in_base = Vector3::from(DEFAULT_BOARD_CENTRE_IN_BASE_M);
    let origin_in_base = centre_in_base - rotation * board.centre_in_board().coords;
    Isometry3::from_parts(Translation3::from(origin_in_base), rotation)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_board_is_valid_and_corners_are_row_major() {
        let board = Checkerboard::default();
        board.validate().expect("valid");
        let c = board.corners_in_board();
        assert_eq!(c.len(), 54);
        assert_eq!(c[1], Point3::new(0.025, 0.0, 0.0));
        assert_eq!(c[9], Point3::new(0.0, 0.025, 0.0));
        assert!(Checkerboard { inner_cols: 8, ..Checkerboard::default() }.validate().is_err());
        assert!(Checkerboard { square_m: f64::NAN, ..Checkerboard::default() }.validate().is_err());
    }

    #[test]
    fn default_pose_faces_the_robot_and_centres_the_pattern() {
        let board = Checkerboard::default();
        let pose = default_base_from_board(&board);
        let z = pose.rotation * Vector3::z();
        assert!((z - Vector3::x()).norm() < 1e-12);
        let centre = pose * board.centre_in_board();
        assert!((centre.coords - Vector3::from(DEFAULT_BOARD_CENTRE_IN_BASE_M)).norm() < 1e-12);
        let mesh = board.mesh(&pose);
        // 70 squares + 4 border strips + backing, two triangles each.
        assert_eq!(mesh.num_triangles(), 2 * (70 + 4 + 1));
    }
}
