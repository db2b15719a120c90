//! The cloud a detector is given: what the sensor observed, and nothing a simulator knows about the scene.
//!
//! [`crate::PointCloud`] may carry per-point truth through the pipeline (the simulator's organ labels and
//! instance ids, which it needs for scoring and for labelled training sets). A detector never receives one:
//! every detector entry point takes an [`ObservedCloud`], which has positions and colours only, so no detector
//! can read truth, by construction rather than by care.

use std::io::Write;
use std::path::Path;

use glam::Vec3;

use crate::error::DetectorError;
use crate::io::ply::{write_ply, write_ply_to, PlyFormat};
use crate::point_cloud::PointCloud;

/// A detector's input cloud: point positions (metres, in the frame the producer names, `base` for stitched
/// clouds) and their sRGB colours, the two arrays of equal length. It has no normals, labels or instances.
///
/// ```
/// use detector::{ObservedCloud, PointCloud};
/// let labelled = PointCloud::from_parts(vec![glam::Vec3::Z], vec![[200, 40, 50]])
///     .and_then(|c| c.with_instances(vec![7]))
///     .expect("one instance per point");
/// let observed = ObservedCloud::from_cloud(&labelled).expect("lengths agree");
/// assert_eq!((observed.len(), observed.colors()[0]), (1, [200, 40, 50]));
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObservedCloud {
    positions: Vec<Vec3>,
    colors: Vec<[u8; 3]>,
}

impl ObservedCloud {
    /// A cloud from its two arrays; errors when their lengths differ.
    pub fn new(positions: Vec<Vec3>, colors: Vec<[u8; 3]>) -> Result<Self, DetectorError> {
        PointCloud::from_parts(positions, colors).map(|c| Self { positions: c.positions, colors: c.colors })
    }

    /// The observed part of `cloud`: its positions and colours. Its normals, labels and instances stay
    /// behind. Errors when `cloud`'s arrays differ in length.
    pub fn from_cloud(cloud: &PointCloud) -> Result<Self, DetectorError> {
        cloud.check_lengths()?;
        Ok(Self { positions: cloud.positions.clone(), colors: cloud.colors.clone() })
    }

    /// Point positions in metres.
    pub fn positions(&self) -> &[Vec3] {
        &self.positions
    }

    /// Point colours, sRGB 0..255, one per position.
    pub fn colors(&self) -> &[[u8; 3]] {
        &self.colors
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Errors on the first non-finite coordinate.
    pub fn validate(&self) -> Result<(), DetectorError> {
        match self.positions.iter().position(|p| !p.is_finite()) {
            Some(index) => Err(DetectorError::NonFinitePoint { index }),
            None => Ok(()),
        }
    }

    /// Writes the cloud to `path` atomically as a binary little-endian PLY with exactly the properties
    /// `x y z` (float) and `red green blue` (uchar).
    pub fn write_ply(&self, path: &Path) -> Result<(), DetectorError> {
        write_ply(&self.as_point_cloud(), path, PlyFormat::BinaryLittleEndian)
    }

    /// [`ObservedCloud::write_ply`] to a writer.
    pub fn write_ply_to(&self, w: &mut impl Write) -> Result<(), DetectorError> {
        write_ply_to(&self.as_point_cloud(), w, PlyFormat::BinaryLittleEndian)
    }

    fn as_point_cloud(&self) -> PointCloud {
        PointCloud { positions: self.positions.clone(), colors: self.colors.clone(), ..PointCloud::default() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truth_stays_behind_and_the_ply_has_only_position_and_colour() {
        let cloud = PointCloud::from_parts(vec![Vec3::new(0.1, 0.2, 1.0), Vec3::ZERO], vec![[1, 2, 3], [4, 5, 6]])
            .and_then(|c| c.with_labels(vec![1, 2]))
            .and_then(|c| c.with_instances(vec![10, 11]))
            .and_then(|c| c.with_normals(vec![Vec3::Z, Vec3::X]))
            .expect("cloud");
        let observed = ObservedCloud::from_cloud(&cloud).expect("observed");
        assert_eq!((observed.positions(), observed.colors()), (&cloud.positions[..], &cloud.colors[..]));
        let mut bytes = Vec::new();
        observed.write_ply_to(&mut bytes).expect("ply");
        let end = bytes.windows(11).position(|w| w == b"end_header\n").expect("header end") + 11;
        let header = std::str::from_utf8(&bytes[..end]).expect("ascii header");
        let properties: Vec<&str> = header.lines().filter(|l| l.starts_with("property")).collect();
        assert_eq!(
            properties,
            [
                "property float x",
                "property float y",
                "property float z",
                "property uchar red",
                "property uchar green",
                "property uchar blue"
            ]
        );
        assert_eq!(bytes.len() - end, 2 * (3 * 4 + 3));
        let bad = PointCloud { positions: vec![Vec3::ZERO], ..PointCloud::default() };
        assert!(ObservedCloud::from_cloud(&bad).is_err());
        assert!(ObservedCloud::new(vec![Vec3::NAN], vec![[0; 3]]).expect("lengths agree").validate().is_err());
    }
}
