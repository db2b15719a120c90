//! Checkerboard corner detection on a rendered colour image: saddle-point candidates, an X-junction test,
//! sub-pixel refinement and ordering into the board's grid. It sees only the image, never the board's pose.
//!
//! 1. Grey image (BT.601 luma, as OpenCV's `cvtColor`), Gaussian smoothing.
//! 2. Candidates: local maxima of the saddle response `S = I_xy² − I_xx·I_yy` (the negated Hessian
//!    determinant, large at X-junctions where the intensity curves up one way and down the other), kept when
//!    above a fraction of the strongest response.
//! 3. X-junction test on a ring around each candidate (in the spirit of the ChESS detector, Bennett &
//!    Lasenby 2014): the ring must cross its mid-grey exactly four times with enough contrast, and opposite
//!    ring samples must agree. This rejects edges and the L-corners where the outer squares meet the border.
//! 4. Sub-pixel refinement as OpenCV's `cornerSubPix` (Förstner 1987): in a window around the estimate q,
//!    every gradient g at p is orthogonal to p − q at an ideal corner, so q = (Σ w g gᵀ)⁻¹ Σ w g gᵀ p,
//!    iterated on a window resampled at the current estimate.
//! 5. Ordering: the grid is grown from a seed corner by predicting each neighbour from the already-found
//!    ones (quadratic extrapolation along rows and columns, which follows perspective), then oriented: the
//!    longer side along x, right-handed in the image (the board is seen from its printed face), and the
//!    origin at the end whose outer square is black (see [`Checkerboard`]).
//!
//! Pixel coordinates follow `sensor_model::lens`: pixel (i, j)'s centre is at u = i, v = j.

use std::collections::{HashMap, VecDeque};

use super::checkerboard::Checkerboard;

/// A single-channel image in 8-bit units stored as `f32`, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct GreyImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Row-major values, `(height, width)`, 0–255.
    pub data: Vec<f32>,
}

impl GreyImage {
    /// The BT.601 luma (0.299 R + 0.587 G + 0.114 B) of a row-major `(height, width, 3)` sRGB image; `None`
    /// when the buffer's length is not `width · height · 3` or the image is empty.
    #[must_use]
    pub fn from_rgb(rgb: &[u8], width: usize, height: usize) -> Option<Self> {
        if width == 0 || height == 0 || rgb.len() != width * height * 3 {
            return None;
        }
        let data = rgb
            .chunks_exact(3)
            .map(|c| 0.299 * f32::from(c[0]) + 0.587 * f32::from(c[1]) + 0.114 * f32::from(c[2]))
            .collect();
        Some(Self { width, height, data })
    }

    /// The value at pixel (x, y), with coordinates clamped into the image (0 for an empty image).
    #[must_use]
    pub fn at(&self, x: isize, y: isize) -> f32 {
        if self.width == 0 || self.height == 0 || self.data.len() < self.width * self.height {
            return 0.0;
        }
        let x = x.clamp(0, self.width as isize - 1) as usize;
        let y = y.clamp(0, self.height as isize - 1) as usize;
        self.data[y * self.width + x]
    }

    /// Bilinear interpolation at (u, v) in pixel-centre coordinates, clamped at the borders.
    #[must_use]
    pub fn bilinear(&self, u: f64, v: f64) -> f64 {
        let (x0, y0) = (u.floor(), v.floor());
        let (fx, fy) = (u - x0, v - y0);
        let (x0, y0) = (x0 as isize, y0 as isize);
        let p = |dx: isize, dy: isize| f64::from(self.at(x0 + dx, y0 + dy));
        (1.0 - fy) * ((1.0 - fx) * p(0, 0) + fx * p(1, 0)) + fy * ((1.0 - fx) * p(0, 1) + fx * p(1, 1))
    }

    /// Separable Gaussian smoothing with standard deviation `sigma_px` (kernel radius ⌈3σ⌉, clamped
    /// borders); `sigma_px ≤ 0` returns a copy.
    #[must_use]
    pub fn gaussian_blur(&self, sigma_px: f64) -> GreyImage {
        if !(sigma_px > 0.0) {
            return self.clone();
        }
        let radius = (3.0 * sigma_px).ceil() as isize;
        let mut kernel: Vec<f32> =
            (-radius..=radius).map(|k| (-((k * k) as f64) / (2.0 * sigma_px * sigma_px)).exp() as f32).collect();
        let sum: f32 = kernel.iter().sum();
        kernel.iter_mut().for_each(|k| *k /= sum);
        let (w, h) = (self.width, self.height);
        let mut tmp = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0;
                for (k, kv) in kernel.iter().enumerate() {
                    acc += kv * self.at(x as isize + k as isize - radius, y as isize);
                }
                tmp[y * w + x] = acc;
            }
        }
        let tmp = GreyImage { width: w, height: h, data: tmp };
        let mut out = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0;
                for (k, kv) in kernel.iter().enumerate() {
                    acc += kv * tmp.at(x as isize, y as isize + k as isize - radius);
                }
                out[y * w + x] = acc;
            }
        }
        GreyImage { width: w, height: h, data: out }
    }
}

/// Settings of [`detect_checkerboard`].
#[derive(Debug, Clone, PartialEq)]
pub struct CornerDetectorConfig {
    /// Gaussian σ of the image the saddle response and the X-junction test use, px (default 1.5).
    pub smoothing_sigma_px: f64,
    /// Half-size of the non-maximum suppression window, px (default 4).
    pub nms_radius_px: usize,
    /// A candidate's saddle response must reach this fraction of the image's strongest (default 0.1).
    pub min_response_fraction: f64,
    /// Radius of the X-junction test ring, px (default 4.5; keep it under half the smallest square).
    pub ring_radius_px: f64,
    /// Smallest max − min along the ring, 8-bit units (default 40).
    pub min_ring_contrast: f64,
    /// Half-size of the sub-pixel refinement window, px (default 5: an 11×11 window, as OpenCV's usual).
    pub subpix_half_window_px: usize,
    /// Iteration cap of the sub-pixel refinement (default 40).
    pub subpix_max_iterations: usize,
    /// The refinement stops when a step is shorter than this, px (default 1e-3).
    pub subpix_epsilon_px: f64,
    /// Gaussian σ of the image the sub-pixel refinement uses, px (default 1; see [`refine_corner_subpix`]).
    pub subpix_sigma_px: f64,
}

impl Default for CornerDetectorConfig {
    fn default() -> Self {
        Self {
            smoothing_sigma_px: 1.5,
            nms_radius_px: 4,
            min_response_fraction: 0.1,
            ring_radius_px: 4.5,
            min_ring_contrast: 40.0,
            subpix_half_window_px: 5,
            subpix_max_iterations: 40,
            subpix_epsilon_px: 1e-3,
            subpix_sigma_px: 1.0,
        }
    }
}

/// Why a board was not found in an image.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CornerError {
    /// The board description is invalid (see [`Checkerboard::validate`]).
    #[error("invalid board `{field}`: {reason}")]
    InvalidBoard {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The image buffer does not match its size.
    #[error("image buffer of {found} bytes does not hold a {width}×{height} RGB image")]
    BadImage {
        /// Width, px.
        width: usize,
        /// Height, px.
        height: usize,
        /// Bytes given.
        found: usize,
    },
    /// Fewer X-junctions than the board has corners.
    #[error("found {found} checkerboard corner candidates, the board has {expected}")]
    TooFewCorners {
        /// Candidates that passed the X-junction test.
        found: usize,
        /// Inner corners of the board.
        expected: usize,
    },
    /// No seed grew into a complete grid of the board's size.
    #[error("no complete {cols}×{rows} grid among {candidates} corner candidates")]
    NoGrid {
        /// Inner corners along x.
        cols: usize,
        /// Inner corners along y.
        rows: usize,
        /// Candidates that passed the X-junction test.
        candidates: usize,
    },
    /// The two end squares look alike, so the board's origin is ambiguous.
    #[error("cannot tell the board's origin: its two end squares differ by only {contrast:.1} grey levels")]
    AmbiguousOrigin {
        /// Difference of the two end squares' mean grey values.
        contrast: f64,
    },
}

/// Number of samples on the X-junction test ring.
const RING_SAMPLES: usize = 16;
/// Seeds tried by the grid growth before giving up.
const MAX_GRID_SEEDS: usize = 12;
/// A predicted neighbour is accepted within this fraction of the grid step.
const GRID_SEARCH_FRACTION: f64 = 0.3;
/// Two refined candidates closer than this are the same corner, px.
const DUPLICATE_RADIUS_PX: f64 = 1.5;
/// Smallest grey difference between the two end squares that decides the origin.
const MIN_END_SQUARE_CONTRAST: f64 = 30.0;

/// Finds the inner corners of `board` in a row-major `(height, width, 3)` sRGB image, sub-pixel, in the
/// board's order ([`Checkerboard::corners_in_board`]: row by row from corner (0, 0)), pixels.
///
/// # Errors
/// [`CornerError`] when the board or buffer is malformed or the whole board is not found.
pub fn detect_checkerboard(
    rgb: &[u8],
    width: usize,
    height: usize,
    board: &Checkerboard,
    cfg: &CornerDetectorConfig,
) -> Result<Vec<[f64; 2]>, CornerError> {
    board.validate().map_err(|(field, reason)| CornerError::InvalidBoard { field, reason })?;
    let grey =
        GreyImage::from_rgb(rgb, width, height).ok_or(CornerError::BadImage { width, height, found: rgb.len() })?;
    let smoothed = grey.gaussian_blur(cfg.smoothing_sigma_px);
    let refine_image = if cfg.subpix_sigma_px > 0.0 { grey.gaussian_blur(cfg.subpix_sigma_px) } else { grey };
    let mut corners: Vec<[f64; 2]> = Vec::new();
    for candidate in saddle_candidates(&smoothed, cfg) {
        if !is_x_junction(&smoothed, candidate, cfg) {
            continue;
        }
        let Some(refined) = refine_corner_subpix(
            &refine_image,
            candidate,
            cfg.subpix_half_window_px,
            cfg.subpix_max_iterations,
            cfg.subpix_epsilon_px,
        ) else {
            continue;
        };
        let moved = (refined[0] - candidate[0]).hypot(refined[1] - candidate[1]);
        if moved > cfg.subpix_half_window_px as f64 {
            continue; // wandered off: not a corner
        }
        if corners.iter().any(|c| (c[0] - refined[0]).hypot(c[1] - refined[1]) < DUPLICATE_RADIUS_PX) {
            continue;
        }
        corners.push(refined);
    }
    if corners.len() < board.num_corners() {
        return Err(CornerError::TooFewCorners { found: corners.len(), expected: board.num_corners() });
    }
    order_into_grid(&corners, board, &smoothed)
}

/// Local maxima of the saddle response `I_xy² − I_xx·I_yy` of a (smoothed) image above
/// `min_response_fraction` of the largest, strongest first, as integer pixel positions.
#[must_use]
pub fn saddle_candidates(smoothed: &GreyImage, cfg: &CornerDetectorConfig) -> Vec<[f64; 2]> {
    let (w, h) = (smoothed.width, smoothed.height);
    let mut response = vec![0.0f32; w * h];
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let (xi, yi) = (x as isize, y as isize);
            let c = smoothed.at(xi, yi);
            let ixx = smoothed.at(xi + 1, yi) - 2.0 * c + smoothed.at(xi - 1, yi);
            let iyy = smoothed.at(xi, yi + 1) - 2.0 * c + smoothed.at(xi, yi - 1);
            let ixy = 0.25
                * (smoothed.at(xi + 1, yi + 1) - smoothed.at(xi + 1, yi - 1) - smoothed.at(xi - 1, yi + 1)
                    + smoothed.at(xi - 1, yi - 1));
            response[y * w + x] = (ixy * ixy - ixx * iyy).max(0.0);
        }
    }
    let max = response.iter().copied().fold(0.0f32, f32::max);
    if !(max > 0.0) {
        return Vec::new();
    }
    let threshold = (cfg.min_response_fraction as f32) * max;
    let r = cfg.nms_radius_px.max(1) as isize;
    let mut peaks: Vec<(f32, usize)> = Vec::new();
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let s = response[y * w + x];
            if s < threshold || s <= 0.0 {
                continue;
            }
            // Strict maximum, ties resolved towards the earlier pixel (deterministic).
            let mut is_max = true;
            'window: for dy in -r..=r {
                for dx in -r..=r {
                    let (xx, yy) = (x as isize + dx, y as isize + dy);
                    if (dx == 0 && dy == 0) || xx < 0 || yy < 0 || xx >= w as isize || yy >= h as isize {
                        continue;
                    }
                    let other = response[yy as usize * w + xx as usize];
                    let earlier = (dy, dx) < (0, 0);
                    if other > s || (other == s && earlier) {
                        is_max = false;
                        break 'window;
                    }
                }
            }
            if is_max {
                peaks.push((s, y * w + x));
            }
        }
    }
    peaks.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    peaks.into_iter().map(|(_, idx)| [(idx % w) as f64, (idx / w) as f64]).collect()
}

/// The X-junction test of a candidate at `p` on the smoothed image (see the module docs).
#[must_use]
pub fn is_x_junction(smoothed: &GreyImage, p: [f64; 2], cfg: &CornerDetectorConfig) -> bool {
    let ring: Vec<f64> = (0..RING_SAMPLES)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / RING_SAMPLES as f64;
            smoothed.bilinear(p[0] + cfg.ring_radius_px * a.cos(), p[1] + cfg.ring_radius_px * a.sin())
        })
        .collect();
    let (lo, hi) = ring.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    let contrast = hi - lo;
    if !(contrast >= cfg.min_ring_contrast) {
        return false;
    }
    let mid = 0.5 * (lo + hi);
    let crossings = (0..RING_SAMPLES).filter(|&k| (ring[k] > mid) != (ring[(k + 1) % RING_SAMPLES] > mid)).count();
    let half = RING_SAMPLES / 2;
    let asymmetry = (0..half).map(|k| (ring[k] - ring[k + half]).abs()).sum::<f64>() / half as f64;
    crossings == 4 && asymmetry < 0.25 * contrast
}

/// Sub-pixel corner position from `initial` by the `cornerSubPix` iteration (see the module docs) on
/// `image`: gradients by central differences at the integer pixels within `half_window` of the current
/// estimate q, Gaussian weights `exp(−|p − q|²/half_window²)` centred on q. Unlike OpenCV, the window is not
/// resampled at q: bilinear resampling of sharp edges biases the result by a phase-dependent few hundredths
/// of a pixel, while on a lightly smoothed image the integer-pixel gradients are unbiased. `None` when the
/// gradients are degenerate (a flat or edge-only window) or the estimate leaves the image.
#[must_use]
pub fn refine_corner_subpix(
    image: &GreyImage,
    initial: [f64; 2],
    half_window: usize,
    max_iterations: usize,
    epsilon_px: f64,
) -> Option<[f64; 2]> {
    let hw = half_window.max(1) as f64;
    let reach = half_window.max(1) as isize + 1;
    let mut q = initial;
    for _ in 0..max_iterations.max(1) {
        let (cx, cy) = (q[0].round() as isize, q[1].round() as isize);
        let (mut a, mut b, mut c, mut bb1, mut bb2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for y in cy - reach..=cy + reach {
            for x in cx - reach..=cx + reach {
                let (dx, dy) = (x as f64 - q[0], y as f64 - q[1]);
                let d2 = dx * dx + dy * dy;
                if d2 > hw * hw {
                    continue;
                }
                let gx = 0.5 * f64::from(image.at(x + 1, y) - image.at(x - 1, y));
                let gy = 0.5 * f64::from(image.at(x, y + 1) - image.at(x, y - 1));
                let w = (-d2 / (hw * hw)).exp();
                let (gxx, gxy, gyy) = (w * gx * gx, w * gx * gy, w * gy * gy);
                a += gxx;
                b += gxy;
                c += gyy;
                bb1 += gxx * dx + gxy * dy;
                bb2 += gxy * dx + gyy * dy;
            }
        }
        let det = a * c - b * b;
        let scale = (a + c).max(f64::MIN_POSITIVE);
        if !(det > 1e-6 * scale * scale) {
            return None;
        }
        let sx = (c * bb1 - b * bb2) / det;
        let sy = (a * bb2 - b * bb1) / det;
        q = [q[0] + sx, q[1] + sy];
        let (w, h) = (image.width as f64, image.height as f64);
        if !(q[0] >= 0.0 && q[1] >= 0.0 && q[0] <= w - 1.0 && q[1] <= h - 1.0) {
            return None;
        }
        if sx.hypot(sy) < epsilon_px {
            break;
        }
    }
    Some(q)
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn add(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] + b[0], a[1] + b[1]]
}

fn norm(a: [f64; 2]) -> f64 {
    a[0].hypot(a[1])
}

/// Orders refined corners into the board's grid (see the module docs), row-major from corner (0, 0).
///
/// # Errors
/// [`CornerError::NoGrid`] when no seed grows into a complete grid of the board's size,
/// [`CornerError::AmbiguousOrigin`] when the end squares cannot tell the origin.
pub fn order_into_grid(
    points: &[[f64; 2]],
    board: &Checkerboard,
    smoothed: &GreyImage,
) -> Result<Vec<[f64; 2]>, CornerError> {
    let (cols, rows) = (board.inner_cols, board.inner_rows);
    let no_grid = CornerError::NoGrid { cols, rows, candidates: points.len() };
    if points.len() < cols * rows {
        return Err(no_grid);
    }
    // Seeds nearest the candidates' median first: the board is most likely there.
    let median = |k: usize| {
        let mut v: Vec<f64> = points.iter().map(|p| p[k]).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let centre = [median(0), median(1)];
    let mut seeds: Vec<usize> = (0..points.len()).collect();
    seeds.sort_by(|&a, &b| norm(sub(points[a], centre)).total_cmp(&norm(sub(points[b], centre))).then(a.cmp(&b)));
    for &seed in seeds.iter().take(MAX_GRID_SEEDS) {
        let Some(grid) = grow_grid(points, seed) else { continue };
        let Some(mut indexed) = normalise_grid(&grid, cols, rows) else {
            continue;
        };
        // `indexed[j][i]` are point indices with i along x; make the grid right-handed in the image.
        let p = |g: &Vec<Vec<usize>>, i: usize, j: usize| points[g[j][i]];
        let di = sub(p(&indexed, 1, 0), p(&indexed, 0, 0));
        let dj = sub(p(&indexed, 0, 1), p(&indexed, 0, 0));
        if di[0] * dj[1] - di[1] * dj[0] < 0.0 {
            indexed.reverse(); // j → rows − 1 − j
        }
        // The outer square diagonally beyond corner (0, 0) is black; beyond the last corner, white.
        let outer = |corner: [f64; 2], inner: [f64; 2]| {
            let s = add(corner, [0.5 * (corner[0] - inner[0]), 0.5 * (corner[1] - inner[1])]);
            let mut acc = 0.0;
            for dy in -1..=1 {
                for dx in -1..=1 {
                    acc += smoothed.bilinear(s[0] + f64::from(dx), s[1] + f64::from(dy));
                }
            }
            acc / 9.0
        };
        let first = outer(p(&indexed, 0, 0), p(&indexed, 1, 1));
        let last = outer(p(&indexed, cols - 1, rows - 1), p(&indexed, cols - 2, rows - 2));
        let contrast = (last - first).abs();
        if contrast < MIN_END_SQUARE_CONTRAST {
            return Err(CornerError::AmbiguousOrigin { contrast });
        }
        if first > last {
            indexed.reverse();
            indexed.iter_mut().for_each(|row| row.reverse());
        }
        return Ok(indexed.iter().flat_map(|row| row.iter().map(|&k| points[k])).collect());
    }
    Err(no_grid)
}

/// Grows a grid of point indices keyed by integer (i, j) from `seed` at (0, 0); `None` when the seed has
/// no two non-parallel neighbours.
fn grow_grid(points: &[[f64; 2]], seed: usize) -> Option<HashMap<(i32, i32), usize>> {
    let origin = points[seed];
    let mut near: Vec<usize> = (0..points.len()).filter(|&k| k != seed).collect();
    near.sort_by(|&a, &b| norm(sub(points[a], origin)).total_cmp(&norm(sub(points[b], origin))).then(a.cmp(&b)));
    let d1 = sub(points[*near.first()?], origin);
    let d2 = near.iter().take(8).map(|&k| sub(points[k], origin)).find(|d| {
        let cos = (d[0] * d1[0] + d[1] * d1[1]) / (norm(*d) * norm(d1));
        cos.abs() < 0.5
    })?;
    let mut grid: HashMap<(i32, i32), usize> = HashMap::new();
    let mut used = vec![false; points.len()];
    grid.insert((0, 0), seed);
    used[seed] = true;
    let mut queue = VecDeque::from([(0i32, 0i32)]);
    while let Some((i, j)) = queue.pop_front() {
        let here = points[grid[&(i, j)]];
        for (di, dj) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
            let key = (i + di, j + dj);
            if grid.contains_key(&key) {
                continue;
            }
            let at = |a: i32, b: i32| grid.get(&(a, b)).map(|&k| points[k]);
            let step = if let Some(back) = at(i - di, j - dj) {
                let s = sub(here, back);
                match at(i - 2 * di, j - 2 * dj) {
                    // Quadratic extrapolation: the step changes smoothly under perspective.
                    Some(back2) => add(s, sub(s, sub(back, back2))),
                    None => s,
                }
            } else {
                // A parallel step of a side neighbour, else the seed's directions.
                let side = [(dj, di), (-dj, -di)]
                    .into_iter()
                    .find_map(|(si, sj)| Some(sub(at(i + si + di, j + sj + dj)?, at(i + si, j + sj)?)));
                side.unwrap_or_else(|| {
                    let d = if di != 0 { d1 } else { d2 };
                    let sign = f64::from(di + dj);
                    [sign * d[0], sign * d[1]]
                })
            };
            let predicted = add(here, step);
            let radius = GRID_SEARCH_FRACTION * norm(step);
            let best = (0..points.len())
                .filter(|&k| !used[k])
                .map(|k| (norm(sub(points[k], predicted)), k))
                .filter(|&(d, _)| d < radius)
                .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            if let Some((_, k)) = best {
                grid.insert(key, k);
                used[k] = true;
                queue.push_back(key);
            }
        }
    }
    Some(grid)
}

/// The grown grid as `rows` rows of `cols` point indices (i along the `cols` side), or `None` unless it
/// is exactly a complete `cols × rows` (or `rows × cols`) block.
fn normalise_grid(grid: &HashMap<(i32, i32), usize>, cols: usize, rows: usize) -> Option<Vec<Vec<usize>>> {
    let (imin, imax) = grid.keys().fold((i32::MAX, i32::MIN), |(lo, hi), k| (lo.min(k.0), hi.max(k.0)));
    let (jmin, jmax) = grid.keys().fold((i32::MAX, i32::MIN), |(lo, hi), k| (lo.min(k.1), hi.max(k.1)));
    let (w, h) = ((imax - imin + 1) as usize, (jmax - jmin + 1) as usize);
    if grid.len() != cols * rows || w * h != cols * rows {
        return None;
    }
    let transpose = if (w, h) == (cols, rows) {
        false
    } else if (w, h) == (rows, cols) {
        true
    } else {
        return None;
    };
    let mut out = vec![vec![0usize; cols]; rows];
    for (&(i, j), &k) in grid {
        let (a, b) = ((i - imin) as usize, (j - jmin) as usize);
        let (x, y) = if transpose { (b, a) } else { (a, b) };
        out[y][x] = k;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic anti-aliased checkerboard image: `cols × rows` inner corners at `origin + i·u + j·v`.
    fn synthetic(board: &Checkerboard, origin: [f64; 2], u: [f64; 2], v: [f64; 2]) -> (Vec<u8>, Vec<[f64; 2]>) {
        let (w, h) = (640usize, 480usize);
        let det = u[0] * v[1] - u[1] * v[0];
        let mut rgb = vec![0u8; w * h * 3];
        let ss = 16;
        for y in 0..h {
            for x in 0..w {
                let mut acc = 0.0;
                for sy in 0..ss {
                    for sx in 0..ss {
                        let px = x as f64 - 0.5 + (sx as f64 + 0.5) / ss as f64 - origin[0];
                        let py = y as f64 - 0.5 + (sy as f64 + 0.5) / ss as f64 - origin[1];
                        // Grid coordinates (a, b) of the sample.
                        let a = (px * v[1] - py * v[0]) / det;
                        let b = (u[0] * py - u[1] * px) / det;
                        let inside = a > -2.0
                            && b > -2.0
                            && a < board.inner_cols as f64 + 1.0
                            && b < board.inner_rows as f64 + 1.0;
                        let sa = (a + 1.0).floor();
                        let sb = (b + 1.0).floor();
                        let in_squares =
                            sa >= 0.0 && sb >= 0.0 && sa <= board.inner_cols as f64 && sb <= board.inner_rows as f64;
                        let value = if !inside {
                            120.0
                        } else if in_squares && Checkerboard::square_is_black(sa as usize, sb as usize) {
                            20.0
                        } else {
                            235.0
                        };
                        acc += value;
                    }
                }
                let g = (acc / (ss * ss) as f64).round() as u8;
                rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&[g, g, g]);
            }
        }
        let truth = (0..board.inner_rows)
            .flat_map(|j| (0..board.inner_cols).map(move |i| (i, j)))
            .map(|(i, j)| add(origin, add([i as f64 * u[0], i as f64 * u[1]], [j as f64 * v[0], j as f64 * v[1]])))
            .collect();
        (rgb, truth)
    }

    #[test]
    fn synthetic_board_is_found_in_order_for_any_rotation() {
        let board = Checkerboard::default();
        for angle_deg in [0.0f64, 17.0, 90.0, 163.0, 200.0, -70.0] {
            let a = angle_deg.to_radians();
            let s = 30.0;
            let u = [s * a.cos(), s * a.sin()];
            let v = [-s * a.sin(), s * a.cos()];
            let centre = [320.0, 240.0];
            let origin = [centre[0] - 4.0 * u[0] - 2.5 * v[0] + 0.3, centre[1] - 4.0 * u[1] - 2.5 * v[1] + 0.2];
            let (rgb, truth) = synthetic(&board, origin, u, v);
            let found = detect_checkerboard(&rgb, 640, 480, &board, &CornerDetectorConfig::default())
                .unwrap_or_else(|e| panic!("{angle_deg}°: {e}"));
            assert_eq!(found.len(), truth.len());
            let worst = found.iter().zip(&truth).map(|(f, t)| norm(sub(*f, *t))).fold(0.0, f64::max);
            assert!(worst < 0.05, "{angle_deg}°: worst corner error {worst} px");
        }
    }

    #[test]
    fn blank_and_malformed_images_are_errors() {
        let board = Checkerboard::default();
        let blank = vec![128u8; 640 * 480 * 3];
        assert!(matches!(
            detect_checkerboard(&blank, 640, 480, &board, &CornerDetectorConfig::default()),
            Err(CornerError::TooFewCorners { .. })
        ));
        assert!(matches!(
            detect_checkerboard(&blank, 640, 481, &board, &CornerDetectorConfig::default()),
            Err(CornerError::BadImage { .. })
        ));
    }
}
