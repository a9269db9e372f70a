//! Python function `felzenszwalb`: graph-based image segmentation (the classical segmenter's).

use numpy::{IntoPyArray, PyArray2, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use crate::args;
use crate::errors::run_detached;

/// Felzenszwalb and Huttenlocher's graph-based segmentation of `image` ((H, W) or (H, W, C)
/// float64): (H, W) int32 labels 0.., numbered in the order their first pixel comes. The rule
/// of scikit-image's `felzenszwalb(image, scale, sigma=0, min_size)` (smooth the image first
/// for its `sigma`), except that tied edge weights are taken in a fixed order. Releases the GIL.
#[pyfunction]
#[pyo3(signature = (image, scale, min_size))]
pub fn felzenszwalb<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
    scale: f64,
    min_size: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<i32>>> {
    let min_size: usize = args::int(min_size, "min_size", "a non-negative number of pixels")?;
    let arr: PyReadonlyArrayDyn<'py, f64> = image.extract().map_err(|_| {
        PyTypeError::new_err(
            "image: expected a numpy array of dtype float64 and shape (H, W) or (H, W, C)",
        )
    })?;
    let shape = arr.shape().to_vec();
    let (h, w, c) = match shape[..] {
        [h, w] => (h, w, 1),
        [h, w, c] => (h, w, c),
        _ => {
            return Err(PyValueError::new_err(format!(
                "image: expected shape (H, W) or (H, W, C), got {shape:?}"
            )))
        }
    };
    let values: Vec<f64> = match arr.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => arr.as_array().iter().copied().collect(),
    };
    let labels = run_detached(py, || {
        planner_core::felzenszwalb(&values, h, w, c, scale, min_size)
    })?;
    let out = ndarray::Array2::from_shape_vec((h, w), labels)
        .map_err(|e| PyValueError::new_err(format!("image: {e}")))?;
    Ok(out.into_pyarray(py))
}
