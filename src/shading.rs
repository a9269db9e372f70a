//! Python function `shade`: the simulated camera's colour step (`planner_core::shading`).

use numpy::PyUntypedArrayMethods;
use numpy::{IntoPyArray, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use crate::arrays::{contiguous, float32_vectors, slices, vector};
use crate::errors::run_detached;
use planner_core::shading::{Returns, Shading, LOOKS};

fn looks(obj: &Bound<'_, PyAny>, arg: &str) -> PyResult<[f32; LOOKS]> {
    let a: PyReadonlyArray1<'_, f32> = vector(obj, arg, "float32")?;
    let v: Vec<f32> = a.as_array().iter().copied().collect();
    v.try_into().map_err(|v: Vec<f32>| {
        PyValueError::new_err(format!(
            "{arg}: expected {LOOKS} values (one per look), got {}",
            v.len()
        ))
    })
}

/// Colours the camera's returns over `sky` ((H, W, 3) uint8, copied): flat pixel `index`
/// (N,) int64, surface `classes` (N,) uint8, `trunk` (N,) bool, range `t`, hit point `x`, `y`,
/// `z` and normal `nx`, `ny`, `nz` (N,) float32; the `texture` ((S, S) uint8) and the colour model (`base`
/// (3, 12) float32, `fine_amp` and `coarse_amp` (12,) float32 and the scalars). Returns the
/// (H, W, 3) uint8 image. Releases the GIL.
#[pyfunction]
#[pyo3(signature = (
    sky, texture, index, classes, trunk, t, x, y, z, nx, ny, nz, base, fine_amp, coarse_amp,
    *, fine_scale, coarse_scale, sun, ambient, diffuse, haze, haze_range, max_range, bare, bark,
    patchy
))]
#[allow(clippy::too_many_arguments)]
pub fn shade<'py>(
    py: Python<'py>,
    sky: &Bound<'py, PyAny>,
    texture: &Bound<'py, PyAny>,
    index: &Bound<'py, PyAny>,
    classes: &Bound<'py, PyAny>,
    trunk: &Bound<'py, PyAny>,
    t: &Bound<'py, PyAny>,
    x: &Bound<'py, PyAny>,
    y: &Bound<'py, PyAny>,
    z: &Bound<'py, PyAny>,
    nx: &Bound<'py, PyAny>,
    ny: &Bound<'py, PyAny>,
    nz: &Bound<'py, PyAny>,
    base: &Bound<'py, PyAny>,
    fine_amp: &Bound<'py, PyAny>,
    coarse_amp: &Bound<'py, PyAny>,
    fine_scale: f32,
    coarse_scale: f32,
    sun: [f32; 3],
    ambient: f32,
    diffuse: f32,
    haze: [f32; 3],
    haze_range: f32,
    max_range: f32,
    bare: u8,
    bark: u8,
    patchy: u8,
) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let sky: PyReadonlyArray3<'py, u8> = sky.extract().map_err(|_| {
        PyTypeError::new_err("sky: expected a numpy array of dtype uint8 and shape (H, W, 3)")
    })?;
    let shape = sky.shape().to_vec();
    if shape[2] != 3 {
        return Err(PyValueError::new_err(format!(
            "sky: expected shape (H, W, 3), got {shape:?}"
        )));
    }
    let texture: PyReadonlyArray2<'py, u8> = texture.extract().map_err(|_| {
        PyTypeError::new_err("texture: expected a numpy array of dtype uint8 and shape (S, S)")
    })?;
    let size = texture.shape()[0];
    if texture.shape()[1] != size {
        return Err(PyValueError::new_err(format!(
            "texture: expected a square array, got {:?}",
            texture.shape()
        )));
    }
    let base: PyReadonlyArray2<'py, f32> = base.extract().map_err(|_| {
        PyTypeError::new_err("base: expected a numpy array of dtype float32 and shape (3, 12)")
    })?;
    if base.shape() != [3, LOOKS] {
        return Err(PyValueError::new_err(format!(
            "base: expected shape (3, {LOOKS}), got {:?}",
            base.shape()
        )));
    }
    let mut base_rows = [[0.0f32; LOOKS]; 3];
    for ((ch, look), v) in base.as_array().indexed_iter() {
        base_rows[ch][look] = *v;
    }
    let model = Shading {
        base: base_rows,
        fine_amp: looks(fine_amp, "fine_amp")?,
        coarse_amp: looks(coarse_amp, "coarse_amp")?,
        fine_scale,
        coarse_scale,
        sun,
        ambient,
        diffuse,
        haze,
        haze_range,
        max_range,
        bare,
        bark,
        patchy,
    };
    let index = vector::<i64>(index, "index", "int64")?;
    let classes = vector::<u8>(classes, "classes", "uint8")?;
    let trunk = vector::<bool>(trunk, "trunk", "bool")?;
    let names = ["t", "x", "y", "z", "nx", "ny", "nz"];
    let floats = float32_vectors(&[t, x, y, z, nx, ny, nz], &names)?;
    let f = slices(&floats, &names)?;
    let returns = Returns {
        index: contiguous(&index, "index")?,
        class: contiguous(&classes, "classes")?,
        trunk: contiguous(&trunk, "trunk")?,
        t: f[0],
        point: [f[1], f[2], f[3]],
        normal: [f[4], f[5], f[6]],
    };
    let mut image: Vec<u8> = sky.as_array().iter().copied().collect();
    // The texture is read in place (a copy of its 256 kB a frame was most of this call's
    // overhead); one not contiguous is copied.
    let copied: Vec<u8>;
    let tex: &[u8] = match texture.as_slice() {
        Ok(t) => t,
        Err(_) => {
            copied = texture.as_array().iter().copied().collect();
            &copied
        }
    };
    run_detached(py, || {
        planner_core::shading::shade(&mut image, tex, size, &model, &returns).map(|_| ())
    })?;
    let out = ndarray::Array3::from_shape_vec((shape[0], shape[1], 3), image)
        .map_err(|e| PyValueError::new_err(format!("sky: {e}")))?;
    Ok(out.into_pyarray(py))
}
