//! Python function `ground_march`: the simulated camera's ground march
//! (`planner_core::camera_ground`).

use numpy::PyUntypedArrayMethods;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;

use crate::arrays::{contiguous, float32_vectors, slices, vector};
use crate::errors::run_detached;
use planner_core::camera_ground::{ground, HeightField, March, Strip, View};

type Hits<'py> = (
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray1<f32>>,
    Bound<'py, PyArray1<f32>>,
);

/// The first ground each pixel of the level strip sees: the world's `height` ((R, C) float32,
/// row = y; a point's sample coordinates are `x * inv + off`), the strip's columns' tan
/// azimuths `tau` (Wv,) float64 and per pixel, in the strip's order, its column `col` (N,)
/// int64 and `zeta`, `hxy`, `a`, `b`, `dz` (N,) float32; the camera's `origin`, the vehicle's
/// `heading`, the mount height, the range and the march's numbers. Returns the ground pixels'
/// positions in the strip's order (int64), their ranges and their rays' map-frame x and y
/// (float32). Releases the GIL.
#[pyfunction]
#[pyo3(signature = (
    height, tau, col, zeta, hxy, a, b, dz, *, inv, off, origin, heading, mount_height,
    max_range, step_rel, step_min, step_max, step_far, step_rel_far, newton_steps, newton_tol,
    bracket, fallback_slack, fallback_steps
))]
#[allow(clippy::too_many_arguments)]
pub fn ground_march<'py>(
    py: Python<'py>,
    height: &Bound<'py, PyAny>,
    tau: &Bound<'py, PyAny>,
    col: &Bound<'py, PyAny>,
    zeta: &Bound<'py, PyAny>,
    hxy: &Bound<'py, PyAny>,
    a: &Bound<'py, PyAny>,
    b: &Bound<'py, PyAny>,
    dz: &Bound<'py, PyAny>,
    inv: f32,
    off: [f32; 2],
    origin: [f32; 3],
    heading: f64,
    mount_height: f64,
    max_range: f64,
    step_rel: f64,
    step_min: f64,
    step_max: f64,
    step_far: f64,
    step_rel_far: f64,
    newton_steps: usize,
    newton_tol: f32,
    bracket: f32,
    fallback_slack: f32,
    fallback_steps: usize,
) -> PyResult<Hits<'py>> {
    let height: PyReadonlyArray2<'py, f32> = height.extract().map_err(|_| {
        PyTypeError::new_err("height: expected a numpy array of dtype float32 and shape (R, C)")
    })?;
    let (rows, cols) = (height.shape()[0], height.shape()[1]);
    // read in place; a field that is not contiguous is copied
    let copied: Vec<f32>;
    let z: &[f32] = match height.as_slice() {
        Ok(z) => z,
        Err(_) => {
            copied = height.as_array().iter().copied().collect();
            &copied
        }
    };
    let tau = vector::<f64>(tau, "tau", "float64")?;
    let col = vector::<i64>(col, "col", "int64")?;
    let names = ["zeta", "hxy", "a", "b", "dz"];
    let floats = float32_vectors(&[zeta, hxy, a, b, dz], &names)?;
    let f = slices(&floats, &names)?;
    let strip = Strip {
        tau: contiguous(&tau, "tau")?,
        col: contiguous(&col, "col")?,
        zeta: f[0],
        hxy: f[1],
        a: f[2],
        b: f[3],
        dz: f[4],
    };
    let view = View {
        origin,
        heading,
        mount_height,
        max_range,
    };
    let march = March {
        step_rel,
        step_min,
        step_max,
        step_far,
        step_rel_far,
        newton_steps,
        newton_tol,
        bracket,
        fallback_slack,
        fallback_steps,
    };
    let hits = run_detached(py, || {
        let field = HeightField::new(z, rows, cols, inv, off)?;
        ground(&field, &strip, &view, &march)
    })?;
    Ok((
        hits.pos.into_pyarray(py),
        hits.t.into_pyarray(py),
        hits.dx.into_pyarray(py),
        hits.dy.into_pyarray(py),
    ))
}
