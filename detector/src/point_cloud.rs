//! The point cloud type: positions, colours and optional normals, labels and instances as a structure of arrays.

use glam::Vec3;
use nalgebra::{Isometry3, Point3, Vector3};

use crate::error::DetectorError;

/// A coloured point cloud, stored as a structure of arrays.
///
/// `positions[i]` (metres, in whatever frame the producer says) has colour `colors[i]` (sRGB, 0..255) and, when
/// the optional arrays are `Some`, normal `normals[i]`, label `labels[i]` and instance `instances[i]`. Every
/// array has the length of `positions` when built through the methods here; [`PointCloud::check_lengths`]
/// checks one built by hand.
///
/// ```
/// use detector::PointCloud;
/// let mut cloud = PointCloud::new();
/// cloud.push(glam::Vec3::new(0.0, 0.0, 1.0), [200, 40, 50]);
/// assert_eq!(cloud.len(), 1);
/// let cloud = cloud.with_labels(vec![3]).expect("one label per point");
/// assert_eq!(cloud.labels, Some(vec![3]));
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    /// Point positions in metres.
    pub positions: Vec<Vec3>,
    /// Point colours, sRGB 0..255, one per position.
    pub colors: Vec<[u8; 3]>,
    /// Unit normals in the frame of the positions, one per position; `None` when the cloud has none.
    /// A zero vector marks a point without a usable normal.
    pub normals: Option<Vec<Vec3>>,
    /// Semantic label per point (e.g. the organ codes of `scene.ply`); `None` when unlabelled.
    pub labels: Option<Vec<i32>>,
    /// Instance id per point (e.g. which fruit); `None` when absent.
    pub instances: Option<Vec<i32>>,
}

/// Open3D's rule for concatenating an optional per-point array (`PointCloud::operator+=`): the result keeps it
/// only when the other cloud has it and this one has it too or was empty.
fn append_attribute<T: Clone>(mine: &mut Option<Vec<T>>, was_empty: bool, theirs: &Option<Vec<T>>) {
    match (mine.as_mut(), theirs) {
        (Some(a), Some(b)) => a.extend_from_slice(b),
        (None, Some(b)) if was_empty => *mine = Some(b.clone()),
        _ => *mine = None,
    }
}

/// Errors unless an optional array is absent or has `positions` entries.
fn check_attribute<T>(attribute: &'static str, values: &Option<Vec<T>>, positions: usize) -> Result<(), DetectorError> {
    match values {
        Some(v) if v.len() != positions => {
            Err(DetectorError::AttributeLengthMismatch { attribute, positions, found: v.len() })
        }
        _ => Ok(()),
    }
}

impl PointCloud {
    /// An empty cloud.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty cloud with room for `capacity` points (no normals, labels or instances).
    #[must_use]
    pub fn with_capacity(capacity: usize) -> Self {
        Self { positions: Vec::with_capacity(capacity), colors: Vec::with_capacity(capacity), ..Self::default() }
    }

    /// A cloud from its two arrays; errors when their lengths differ.
    pub fn from_parts(positions: Vec<Vec3>, colors: Vec<[u8; 3]>) -> Result<Self, DetectorError> {
        let cloud = Self { positions, colors, ..Self::default() };
        cloud.check_lengths()?;
        Ok(cloud)
    }

    /// The cloud with `normals` (one per point); errors when the length differs from the positions'.
    pub fn with_normals(mut self, normals: Vec<Vec3>) -> Result<Self, DetectorError> {
        self.normals = Some(normals);
        check_attribute("normals", &self.normals, self.len())?;
        Ok(self)
    }

    /// The cloud with `labels` (one per point); errors when the length differs from the positions'.
    pub fn with_labels(mut self, labels: Vec<i32>) -> Result<Self, DetectorError> {
        self.labels = Some(labels);
        check_attribute("labels", &self.labels, self.len())?;
        Ok(self)
    }

    /// The cloud with `instances` (one per point); errors when the length differs from the positions'.
    pub fn with_instances(mut self, instances: Vec<i32>) -> Result<Self, DetectorError> {
        self.instances = Some(instances);
        check_attribute("instances", &self.instances, self.len())?;
        Ok(self)
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Appends one point with its colour.
    ///
    /// The point has no normal, label or instance, so, by [`PointCloud::append`]'s rule, a cloud that carries
    /// those arrays drops them (they become `None`). Build the arrays directly to keep them.
    pub fn push(&mut self, p: Vec3, c: [u8; 3]) {
        self.positions.push(p);
        self.colors.push(c);
        self.normals = None;
        self.labels = None;
        self.instances = None;
    }

    /// The points at `indices`, in that order, with all their arrays (Open3D's `select_by_index`).
    ///
    /// # Panics
    /// When an index is out of range: indices come from this crate's own filters, so that is a bug.
    #[must_use]
    pub fn select(&self, indices: &[usize]) -> PointCloud {
        fn pick<T: Copy>(values: &Option<Vec<T>>, indices: &[usize]) -> Option<Vec<T>> {
            values.as_ref().map(|v| indices.iter().map(|&i| v[i]).collect())
        }
        PointCloud {
            positions: indices.iter().map(|&i| self.positions[i]).collect(),
            colors: indices.iter().map(|&i| self.colors[i]).collect(),
            normals: pick(&self.normals, indices),
            labels: pick(&self.labels, indices),
            instances: pick(&self.instances, indices),
        }
    }

    /// The cloud with every position mapped by `a_from_b` (the cloud is in frame b, the result in frame a);
    /// normals are rotated by its rotation, labels and instances kept.
    ///
    /// The arithmetic is done in f64 and rounded once to f32.
    #[must_use]
    pub fn transform(&self, a_from_b: &Isometry3<f64>) -> PointCloud {
        let positions = self
            .positions
            .iter()
            .map(|p| {
                let q = a_from_b * Point3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z));
                Vec3::new(q.x as f32, q.y as f32, q.z as f32)
            })
            .collect();
        let normals = self.normals.as_ref().map(|normals| {
            normals
                .iter()
                .map(|n| {
                    let m = a_from_b.rotation * Vector3::new(f64::from(n.x), f64::from(n.y), f64::from(n.z));
                    Vec3::new(m.x as f32, m.y as f32, m.z as f32)
                })
                .collect()
        });
        PointCloud {
            positions,
            colors: self.colors.clone(),
            normals,
            labels: self.labels.clone(),
            instances: self.instances.clone(),
        }
    }

    /// Appends all points of `other` (which must be in the same frame).
    ///
    /// Normals, labels and instances follow Open3D's `+=`: each is kept when `other` has it and this cloud has
    /// it too or was empty; otherwise this cloud's array becomes `None`. Unlike Open3D, appending an empty
    /// cloud changes nothing: a view that the filters emptied must not strip the stitched cloud's labels.
    pub fn append(&mut self, other: &PointCloud) {
        if other.is_empty() {
            return;
        }
        let was_empty = self.is_empty();
        self.positions.extend_from_slice(&other.positions);
        self.colors.extend_from_slice(&other.colors);
        append_attribute(&mut self.normals, was_empty, &other.normals);
        append_attribute(&mut self.labels, was_empty, &other.labels);
        append_attribute(&mut self.instances, was_empty, &other.instances);
    }

    /// Checks that colours and every present optional array have the positions' length.
    pub fn check_lengths(&self) -> Result<(), DetectorError> {
        let n = self.positions.len();
        if n != self.colors.len() {
            return Err(DetectorError::CloudLengthMismatch { positions: n, colors: self.colors.len() });
        }
        check_attribute("normals", &self.normals, n)?;
        check_attribute("labels", &self.labels, n)?;
        check_attribute("instances", &self.instances, n)
    }

    /// Checks lengths and that every coordinate is finite (normals are not checked: a zero or NaN normal is
    /// "no normal", not a broken cloud).
    pub fn validate(&self) -> Result<(), DetectorError> {
        self.check_lengths()?;
        match self.positions.iter().position(|p| !p.is_finite()) {
            Some(index) => Err(DetectorError::NonFinitePoint { index }),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn select_transform_append() {
        let mut cloud = PointCloud::new();
        cloud.push(Vec3::new(1.0, 0.0, 0.0), [1, 2, 3]);
        cloud.push(Vec3::new(0.0, 1.0, 0.0), [4, 5, 6]);
        let picked = cloud.select(&[1]);
        assert_eq!(picked.positions, vec![Vec3::new(0.0, 1.0, 0.0)]);
        assert_eq!(picked.colors, vec![[4, 5, 6]]);

        let a_from_b = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 1.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        );
        let moved = cloud.transform(&a_from_b);
        assert!((moved.positions[0] - Vec3::new(0.0, 1.0, 1.0)).length() < 1e-6);
        assert!((moved.positions[1] - Vec3::new(-1.0, 0.0, 1.0)).length() < 1e-6);

        let mut all = cloud.clone();
        all.append(&moved);
        assert_eq!(all.len(), 4);
        assert_eq!(all.colors[3], [4, 5, 6]);
    }

    #[test]
    fn mismatched_lengths_are_errors() {
        assert!(PointCloud::from_parts(vec![Vec3::ZERO], vec![]).is_err());
        let bad = PointCloud { positions: vec![Vec3::ZERO], colors: vec![], ..PointCloud::default() };
        assert!(bad.check_lengths().is_err());
        let nan = PointCloud { positions: vec![Vec3::NAN], colors: vec![[0; 3]], ..PointCloud::default() };
        assert!(matches!(nan.validate(), Err(DetectorError::NonFinitePoint { index: 0 })));
    }

    fn two_point_cloud_with_attributes() -> PointCloud {
        PointCloud::from_parts(vec![Vec3::new(1.0, 0.0, 0.0), Vec3::new(0.0, 1.0, 0.0)], vec![[1, 2, 3], [4, 5, 6]])
            .and_then(|c| c.with_normals(vec![Vec3::X, Vec3::Z]))
            .and_then(|c| c.with_labels(vec![7, 8]))
            .and_then(|c| c.with_instances(vec![-1, 42]))
            .expect("consistent lengths")
    }

    #[test]
    fn attributes_follow_select_and_transform() {
        let cloud = two_point_cloud_with_attributes();
        let picked = cloud.select(&[1, 0, 1]);
        assert_eq!(picked.normals, Some(vec![Vec3::Z, Vec3::X, Vec3::Z]));
        assert_eq!(picked.labels, Some(vec![8, 7, 8]));
        assert_eq!(picked.instances, Some(vec![42, -1, 42]));
        assert!(picked.check_lengths().is_ok());

        // 90° about z, shifted: normals rotate but do not translate.
        let a_from_b = Isometry3::from_parts(
            Translation3::new(5.0, 5.0, 5.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        );
        let moved = cloud.transform(&a_from_b);
        let normals = moved.normals.as_ref().expect("normals kept");
        assert!((normals[0] - Vec3::Y).length() < 1e-6);
        assert!((normals[1] - Vec3::Z).length() < 1e-6);
        assert_eq!(moved.labels, cloud.labels);
        assert_eq!(moved.instances, cloud.instances);
    }

    #[test]
    fn append_and_push_follow_open3d_rule() {
        let with = two_point_cloud_with_attributes();
        // Empty + with: takes the other's arrays.
        let mut all = PointCloud::new();
        all.append(&with);
        assert_eq!(all, with);
        // with + with: concatenated.
        all.append(&with);
        assert_eq!(all.labels, Some(vec![7, 8, 7, 8]));
        assert!(all.check_lengths().is_ok());
        // with + without: dropped, never left inconsistent.
        let mut without = PointCloud::new();
        without.push(Vec3::ZERO, [0; 3]);
        all.append(&without);
        assert_eq!((all.len(), all.normals.as_ref(), all.labels.as_ref()), (5, None, None));
        assert!(all.instances.is_none() && all.check_lengths().is_ok());
        // Appending nothing keeps everything (an emptied view in a stitch).
        let mut kept = with.clone();
        kept.append(&PointCloud::new());
        assert_eq!(kept, with);
        // push on a cloud with arrays drops them too.
        let mut pushed = with.clone();
        pushed.push(Vec3::ONE, [9; 3]);
        assert!(pushed.normals.is_none() && pushed.check_lengths().is_ok());
    }

    #[test]
    fn attribute_length_mismatches_are_errors() {
        let cloud = PointCloud::from_parts(vec![Vec3::ZERO; 3], vec![[0; 3]; 3]).expect("cloud");
        assert!(matches!(
            cloud.clone().with_normals(vec![Vec3::Z; 2]),
            Err(DetectorError::AttributeLengthMismatch { attribute: "normals", positions: 3, found: 2 })
        ));
        assert!(cloud.clone().with_labels(vec![0; 4]).is_err());
        assert!(cloud.clone().with_instances(vec![]).is_err());
        let mut bad = cloud.clone();
        bad.labels = Some(vec![1]);
        assert!(bad.validate().is_err());
    }
}
