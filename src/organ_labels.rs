//! The simulator's per-point truth: the organ of each point of a stitched cloud, from the instance ids the
//! capture's instance image carried through the pipeline. Used for labelled training sets (`generate`,
//! `train`) and for the FP kinds of `eval`'s records; never handed to a detector.

use std::collections::HashMap;

use anyhow::{bail, Result};

/// The organ code of each instance id in `instances` (−1 for no instance or one the mesh lacks): an instance
/// has one organ in the scene mesh, so the capture's instance ids carried through the pipeline name each point's
/// organ. Errors when an instance has faces of two organs.
pub fn organ_codes(mesh: &scenes::SceneMesh, instances: &[i32]) -> Result<Vec<i32>> {
    let mut organ_of: HashMap<u32, i32> = HashMap::new();
    for (&i, o) in mesh.face_instance.iter().zip(&mesh.face_organ) {
        if *organ_of.entry(i).or_insert(o.code()) != o.code() {
            bail!("instance {i} has faces of two organs: per-point labels would be ambiguous");
        }
    }
    Ok(instances.iter().map(|&i| u32::try_from(i).ok().and_then(|i| organ_of.get(&i).copied()).unwrap_or(-1)).collect())
}

/// Sets `cloud.labels` to each point's organ code ([`organ_codes`] of its instances); a cloud without instances
/// gets −1 everywhere, and keeps an instance array of −1.
pub fn label_organs(mesh: &scenes::SceneMesh, cloud: &mut detector::PointCloud) -> Result<()> {
    let n = cloud.len();
    let instances = cloud.instances.take().unwrap_or_else(|| vec![-1; n]);
    cloud.labels = Some(organ_codes(mesh, &instances)?);
    cloud.instances = Some(instances);
    Ok(())
}
