//! `lychee_sim._native`: the Rust side of the Python package. The public API and its documentation live in
//! `lychee_sim/__init__.py`; these functions return plain dicts of numpy arrays that it wraps.
//!
//! Every function releases the GIL while the simulator works. Errors become `ValueError` (bad arguments),
//! `OSError` (files) or `RuntimeError` (anything else), with the CLI's one-line message.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use lychee_sim::detectors::{InProcessDetector, SceneDetector};
use lychee_sim::generate::scene_data::{SceneData, ViewData};
use lychee_sim::generate::SceneMaker;
use lychee_sim::runner::RunContext;
use lychee_sim::scenario::Scenario;
use scenes::OcclusionLevel;

/// What kind of Python exception an error becomes when nothing in its chain says otherwise.
#[derive(Clone, Copy)]
enum Kind {
    Value,
    Os,
    Runtime,
}

/// The Python exception of `e`: `OSError` when a file could not be read or written (an I/O error in its chain),
/// else `kind`; the message is the CLI's line.
fn py_err(e: &anyhow::Error, kind: Kind) -> PyErr {
    let line = lychee_sim::error_line(e);
    // The crates' own I/O errors carry the path and the OS error in one message.
    let io = e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>().is_some()
            || matches!(c.downcast_ref::<learned::LearnedError>(), Some(learned::LearnedError::Io { .. }))
            || matches!(c.downcast_ref::<detector::DetectorError>(), Some(detector::DetectorError::Io { .. }))
    });
    match (io, kind) {
        (true, _) | (false, Kind::Os) => PyOSError::new_err(line),
        (false, Kind::Value) => PyValueError::new_err(line),
        (false, Kind::Runtime) => PyRuntimeError::new_err(line),
    }
}

fn value_error(message: String) -> PyErr {
    PyValueError::new_err(message)
}

/// A scenario by name or TOML path, as `--scenario` takes it: a file that cannot be read is an `OSError`, a
/// scenario that does not parse or validate a `ValueError`.
fn load_scenario(name_or_path: &str) -> PyResult<Scenario> {
    Scenario::load(name_or_path).map_err(|e| match e {
        lychee_sim::scenario::ScenarioError::Read { .. } => PyOSError::new_err(format!("{e}")),
        other => PyValueError::new_err(format!("{other}")),
    })
}

/// A run's context and scene maker, kept between calls: a training loop asks for scenes of one run one by one,
/// and the hand-eye estimates and the `[mix]` contexts are the run's, not the scene's.
struct Run {
    /// The scenario's identity (its canonical JSON's SHA-256) and the run seed.
    key: (String, u64),
    ctx: RunContext,
    maker: SceneMaker,
}

/// The runs last used, most recent last.
static RUNS: Mutex<Vec<Arc<Run>>> = Mutex::new(Vec::new());
const RUNS_KEPT: usize = 4;

/// The run of `scenario` seeded `seed`, made once per process.
fn run_of(scenario: Scenario, seed: u64) -> anyhow::Result<Arc<Run>> {
    let key = (lychee_sim::generate::scenario_id(&scenario)?.sha256, seed);
    let mut runs = RUNS.lock().map_err(|_| anyhow::anyhow!("a thread panicked while making a run"))?;
    if let Some(i) = runs.iter().position(|r| r.key == key) {
        let run = runs.remove(i);
        runs.push(Arc::clone(&run));
        return Ok(run);
    }
    // Scenes are made without detecting (the approach view's detector is the episode's own), so the scenario's
    // detector is not loaded.
    let name = scenario.detector.name.clone();
    let geometric = SceneDetector::from_name("geometric", scenario.detector.timeout(), None)?;
    let ctx = RunContext::with_detector(scenario, &name, geometric)?;
    let maker = SceneMaker::new(&ctx, seed, false)?;
    let run = Arc::new(Run { key, ctx, maker });
    runs.push(Arc::clone(&run));
    if runs.len() > RUNS_KEPT {
        runs.remove(0);
    }
    Ok(run)
}

fn level_of(name: &str) -> PyResult<OcclusionLevel> {
    match OcclusionLevel::from_name(name) {
        Some(OcclusionLevel::Hidden) => {
            Err(value_error("level `hidden` cannot be requested (hidden targets are not scored)".into()))
        }
        Some(l) => Ok(l),
        None => Err(value_error(format!("unknown level `{name}` (unobstructed, slight, severe)"))),
    }
}

/// An N×6 float32 array: x y z in the base frame, metres, then r g b in 0–1 (colour / 255). Episodes and the
/// clouds handed to a callable detector both come through here, so a `cmd:` program that divides the PLY's bytes
/// by 255 sees the same values.
fn cloud_array<'py>(py: Python<'py>, positions: &[glam::Vec3], colors: &[[u8; 3]]) -> PyResult<Bound<'py, PyAny>> {
    let mut flat = Vec::with_capacity(positions.len() * 6);
    for (p, c) in positions.iter().zip(colors) {
        flat.extend_from_slice(&[p.x, p.y, p.z]);
        flat.extend(c.iter().map(|&v| f32::from(v) / 255.0));
    }
    Ok(PyArray1::from_vec(py, flat).reshape([positions.len(), 6])?.into_any())
}

fn int_array<'py>(py: Python<'py>, values: Option<&Vec<i32>>, n: usize) -> Bound<'py, PyAny> {
    PyArray1::from_vec(py, values.cloned().unwrap_or_else(|| vec![-1; n])).into_any()
}

fn rows_array<'py>(py: Python<'py>, rows: &[[f64; 4]; 4]) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, rows.iter().flatten().copied().collect()).reshape([4, 4])?.into_any())
}

fn view_dict<'py>(py: Python<'py>, v: ViewData) -> PyResult<Bound<'py, PyDict>> {
    let (d, c) = (v.calibration.depth_camera, v.calibration.color_camera);
    let (h, w) = (d.height as usize, d.width as usize);
    let d_out = PyDict::new(py);
    d_out.set_item("name", v.name)?;
    // depth.png / 1000, in float32.
    let depth_m: Vec<f32> = v.depth_mm.iter().map(|&mm| f32::from(mm) / 1000.0).collect();
    d_out.set_item("depth_m", PyArray1::from_vec(py, depth_m).reshape([h, w])?)?;
    d_out.set_item("ir", PyArray1::from_vec(py, v.ir).reshape([h, w])?)?;
    d_out.set_item("color", PyArray1::from_vec(py, v.color_rgb).reshape([c.height as usize, c.width as usize, 3])?)?;
    let calibration =
        serde_json::to_string(&v.calibration).map_err(|e| PyRuntimeError::new_err(format!("calibration: {e}")))?;
    d_out.set_item("calibration_json", calibration)?;
    d_out.set_item("base_from_depth", rows_array(py, &v.base_from_depth)?)?;
    Ok(d_out)
}

/// A target as the Python API spells it (f32 as `targets.json` writes them: the same decimal digits).
#[derive(serde::Serialize)]
struct TargetDict<'a> {
    id: u32,
    primary: bool,
    picking_point: [f32; 3],
    stem_axis: [f32; 3],
    cut_segment: [[f32; 3]; 2],
    /// The scene's requested level, for its primary target only.
    requested_level: Option<&'a str>,
    measured_level: &'a str,
    occlusion_ratio: f32,
}

/// The targets as the Python API spells them, as JSON.
fn targets_json(scene: &SceneData) -> PyResult<String> {
    let targets: Vec<TargetDict<'_>> = scene
        .targets
        .iter()
        .map(|t| TargetDict {
            id: t.id,
            primary: t.primary,
            picking_point: t.picking_point,
            stem_axis: t.stem_axis,
            cut_segment: t.cut_segment,
            requested_level: t.primary.then(|| scene.requested_level.name()),
            measured_level: &t.occlusion_level,
            occlusion_ratio: t.occlusion_ratio,
        })
        .collect();
    serde_json::to_string(&targets).map_err(|e| PyRuntimeError::new_err(format!("targets: {e}")))
}

fn scene_dict<'py>(py: Python<'py>, scene: SceneData) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("index", scene.index)?;
    out.set_item("seed", scene.seed)?;
    out.set_item("requested_level", scene.requested_level.name())?;
    out.set_item("measured_level", scene.measured_level.name())?;
    out.set_item("sky", scene.sky.name())?;
    out.set_item("aimed", scene.aimed)?;
    out.set_item("targets_json", targets_json(&scene)?)?;
    out.set_item("cloud", cloud_array(py, &scene.cloud.positions, &scene.cloud.colors)?)?;
    out.set_item("labels", int_array(py, scene.cloud.labels.as_ref(), scene.cloud.len()))?;
    out.set_item("instances", int_array(py, scene.cloud.instances.as_ref(), scene.cloud.len()))?;
    out.set_item("stitched_cloud", cloud_array(py, &scene.stitched.positions, &scene.stitched.colors)?)?;
    out.set_item("stitched_labels", int_array(py, scene.stitched.labels.as_ref(), scene.stitched.len()))?;
    out.set_item("stitched_instances", int_array(py, scene.stitched.instances.as_ref(), scene.stitched.len()))?;
    let views = PyList::empty(py);
    for v in scene.views {
        views.append(view_dict(py, v)?)?;
    }
    out.set_item("views", views)?;
    let approach = PyList::empty(py);
    for v in scene.approach_views {
        approach.append(view_dict(py, v)?)?;
    }
    out.set_item("approach_views", approach)?;
    Ok(out)
}

/// Scene `index` of `generate --seed SEED --scenario SCENARIO`, at `level` when given, as a dict of arrays.
#[pyfunction]
#[pyo3(signature = (seed, index, level, scenario))]
fn episode<'py>(
    py: Python<'py>,
    seed: u64,
    index: u64,
    level: Option<&str>,
    scenario: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let level = level.map(level_of).transpose()?;
    let scenario = load_scenario(scenario)?;
    let scene = py
        .detach(|| -> anyhow::Result<SceneData> {
            let run = run_of(scenario, seed)?;
            let voxel_size_m = run.ctx.scenario.pipeline.voxel_size_m;
            run.maker.make(&run.ctx, index, level, |_, made| SceneData::of_made(made, voxel_size_m))
        })
        .map_err(|e| py_err(&e, Kind::Runtime))?;
    scene_dict(py, scene)
}

/// The indices of the complete scenes of the set at `path`, ascending.
#[pyfunction]
fn set_indices(py: Python<'_>, path: PathBuf) -> PyResult<Vec<u64>> {
    py.detach(|| lychee_sim::generate::complete_scene_indices(&path)).map_err(|e| py_err(&e, Kind::Os))
}

/// Scene `index` of the set at `path`, with `cloud.ply` voxelised at `voxel_size_m`.
#[pyfunction]
fn read_scene<'py>(py: Python<'py>, path: PathBuf, index: u64, voxel_size_m: f32) -> PyResult<Bound<'py, PyDict>> {
    if !(voxel_size_m.is_finite() && voxel_size_m > 0.0) {
        return Err(value_error(format!("voxel_size_m must be positive, got {voxel_size_m}")));
    }
    let scene = py.detach(|| SceneData::read(&path, index, voxel_size_m)).map_err(|e| py_err(&e, Kind::Os))?;
    scene_dict(py, scene)
}

/// The observed cloud of an N×6 array (x y z, r g b in 0–1), as detectors get it.
fn observed_cloud(cloud: &PyReadonlyArray2<'_, f32>) -> PyResult<detector::ObservedCloud> {
    if cloud.shape()[1] != 6 {
        return Err(value_error(format!("the cloud must be N×6 (x y z r g b), got N×{}", cloud.shape()[1])));
    }
    let a = cloud.as_array();
    let mut positions = Vec::with_capacity(a.nrows());
    let mut colors = Vec::with_capacity(a.nrows());
    for (i, row) in a.rows().into_iter().enumerate() {
        if row.iter().any(|v| !v.is_finite()) {
            return Err(value_error(format!("the cloud's row {i} has a non-finite value")));
        }
        if row.iter().skip(3).any(|v| !(0.0..=1.0).contains(v)) {
            return Err(value_error(format!("the cloud's row {i}: r g b must lie in 0–1")));
        }
        positions.push(glam::Vec3::new(row[0], row[1], row[2]));
        // The inverse of `cloud_array`'s colour / 255: the exact byte back.
        colors.push([0, 1, 2].map(|k| (row[3 + k] * 255.0).round() as u8));
    }
    detector::ObservedCloud::new(positions, colors).map_err(|e| value_error(e.to_string()))
}

/// Detections as an M×7 float32 array: x y z score, then the stem's unit axis (NaN where the detector gives none).
fn detections_array<'py>(py: Python<'py>, dets: &[detector::Detection]) -> PyResult<Bound<'py, PyAny>> {
    let mut flat = Vec::with_capacity(dets.len() * 7);
    for d in dets {
        flat.extend_from_slice(&d.picking_point_in_base);
        flat.push(d.score);
        flat.extend_from_slice(&d.stem_axis_in_base.unwrap_or([f32::NAN; 3]));
    }
    Ok(PyArray1::from_vec(py, flat).reshape([dets.len(), 7])?.into_any())
}

/// Runs the built-in detector `name` (with `weights` for `fcaf3d-lychee`) on an N×6 cloud.
#[pyfunction]
#[pyo3(signature = (cloud, name, weights))]
fn detect<'py>(
    py: Python<'py>,
    cloud: PyReadonlyArray2<'py, f32>,
    name: &str,
    weights: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    let observed = observed_cloud(&cloud)?;
    drop(cloud);
    let timeout = lychee_sim::scenario::DetectorSection::default().timeout();
    let dets = py
        .detach(|| -> anyhow::Result<_> {
            let d = SceneDetector::from_name(name, timeout, weights.as_deref())?;
            d.detect(&observed, 0)
        })
        .map_err(|e| py_err(&e, Kind::Value))?;
    detections_array(py, &dets)
}

/// The detections a Python callable returned, as `wrap_detector` in `__init__.py` hands them over: a contiguous
/// M×4 or M×7 float64 array.
fn detections_of(array: &Bound<'_, PyAny>) -> anyhow::Result<Vec<detector::Detection>> {
    let a: PyReadonlyArray2<'_, f64> =
        array.extract().map_err(|e| anyhow::anyhow!("the detector returned no M×4 or M×7 array: {e}"))?;
    let a = a.as_array();
    if a.ncols() != 4 && a.ncols() != 7 {
        anyhow::bail!(
            "the detector returned M×{} values; expected M×4 (x y z score) or M×7 (and the stem axis)",
            a.ncols()
        );
    }
    Ok(a.rows()
        .into_iter()
        .map(|r| {
            let mut d = detector::Detection::with_default_box([r[0] as f32, r[1] as f32, r[2] as f32], r[3] as f32);
            if a.ncols() == 7 && !(r[4].is_nan() && r[5].is_nan() && r[6].is_nan()) {
                d.stem_axis_in_base = Some([r[4] as f32, r[5] as f32, r[6] as f32]);
            }
            d
        })
        .collect())
}

/// The in-process detector of a Python callable. The first exception it raises is kept, to be raised again
/// as it is once the evaluation stops.
fn callable_detector(callable: Py<PyAny>, raised: Arc<Mutex<Option<PyErr>>>) -> SceneDetector {
    SceneDetector::InProcess(InProcessDetector(Arc::new(move |cloud: &detector::ObservedCloud| {
        Python::attach(|py| {
            let result =
                cloud_array(py, cloud.positions(), cloud.colors()).and_then(|arr| callable.bind(py).call1((arr,)));
            match result {
                Ok(out) => detections_of(&out),
                Err(e) => {
                    let line = e.to_string();
                    if let Ok(mut slot) = raised.lock() {
                        slot.get_or_insert(e);
                    }
                    Err(anyhow::anyhow!("the detector raised {line}"))
                }
            }
        })
    })))
}

/// Scores a detector on `scenes_per_level` scenes per level of `scenario` (eval's loop, matcher and cut test);
/// returns `report.json`'s text, and writes eval's outputs to `out` when given.
#[allow(clippy::too_many_arguments)]
fn run_evaluation(
    py: Python<'_>,
    scenario: Scenario,
    detector: Result<SceneDetector, String>,
    name: &str,
    seed: Option<u64>,
    scenes_per_level: Option<usize>,
    out: Option<PathBuf>,
    progress: bool,
    raised: Option<Arc<Mutex<Option<PyErr>>>>,
) -> PyResult<String> {
    lychee_sim::evaluate::check_eval_scenario(&scenario).map_err(|e| py_err(&e, Kind::Value))?;
    let n = scenes_per_level.unwrap_or(scenario.scenes_per_level);
    if n == 0 {
        return Err(value_error("scenes_per_level must be at least 1".into()));
    }
    let seed = seed.unwrap_or(scenario.seed);
    let ctx = match detector {
        Ok(d) => RunContext::with_detector(scenario, name, d),
        Err(name) => {
            let mut scenario = scenario;
            scenario.detector.name = name;
            RunContext::new(scenario)
        }
    }
    .map_err(|e| py_err(&e, Kind::Value))?;
    if let Some(dir) = &out {
        lychee_sim::evaluate::prepare_output_dir(dir).map_err(|e| py_err(&e, Kind::Os))?;
    }
    let provenance = lychee_sim::provenance::Provenance::of_this_run();
    let result = py.detach(|| -> anyhow::Result<String> {
        let e = lychee_sim::evaluate::evaluate_with_figures(&ctx, seed, n, 0, progress)?;
        if let Some(dir) = &out {
            lychee_sim::evaluate::write_outputs_with_figures(
                dir,
                &e.report,
                &e.timing,
                &provenance,
                &e.calibrations,
                Some(&e.figures),
            )?;
        }
        String::from_utf8(e.report.to_json()).map_err(|e| anyhow::anyhow!("report.json: {e}"))
    });
    result.map_err(|e| {
        // The callable's own exception, as it was raised, rather than our line about it.
        match raised.and_then(|r| r.lock().ok().and_then(|mut slot| slot.take())) {
            Some(err) => err,
            None => py_err(&e, Kind::Runtime),
        }
    })
}

/// `evaluate` with a detector named as `--detector` names it (`geometric`, `fcaf3d-lychee`, `cmd:"…"`).
#[pyfunction]
#[pyo3(signature = (name, weights, scenario, seed, scenes_per_level, out, progress))]
#[allow(clippy::too_many_arguments)]
fn evaluate_named(
    py: Python<'_>,
    name: String,
    weights: Option<PathBuf>,
    scenario: &str,
    seed: Option<u64>,
    scenes_per_level: Option<usize>,
    out: Option<PathBuf>,
    progress: bool,
) -> PyResult<String> {
    let mut scenario = load_scenario(scenario)?;
    if weights.is_some() {
        scenario.detector.weights = weights;
    }
    run_evaluation(py, scenario, Err(name.clone()), &name, seed, scenes_per_level, out, progress, None)
}

/// `evaluate` with a Python callable, reported as detector `name`.
#[pyfunction]
#[pyo3(signature = (callable, name, scenario, seed, scenes_per_level, out, progress))]
#[allow(clippy::too_many_arguments)]
fn evaluate_callable(
    py: Python<'_>,
    callable: Py<PyAny>,
    name: String,
    scenario: &str,
    seed: Option<u64>,
    scenes_per_level: Option<usize>,
    out: Option<PathBuf>,
    progress: bool,
) -> PyResult<String> {
    let scenario = load_scenario(scenario)?;
    let raised = Arc::new(Mutex::new(None));
    let detector = callable_detector(callable, Arc::clone(&raised));
    run_evaluation(py, scenario, Ok(detector), &name, seed, scenes_per_level, out, progress, Some(raised))
}

/// The native module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", lychee_sim::VERSION)?;
    m.add("COMMIT", lychee_sim::provenance::COMMIT)?;
    m.add_function(wrap_pyfunction!(episode, m)?)?;
    m.add_function(wrap_pyfunction!(set_indices, m)?)?;
    m.add_function(wrap_pyfunction!(read_scene, m)?)?;
    m.add_function(wrap_pyfunction!(detect, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate_named, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate_callable, m)?)?;
    Ok(())
}
