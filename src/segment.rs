//! Python function `felzenszwalb`: graph-based image segmentation (the classical segmenter's).

use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArrayDyn,
    PyUntypedArrayMethods,
};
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

/// Region merging (the classical segmenter's `split_and_merge` loop): `counts` (N,) float64
/// pixels per piece, `sums` and `squares` (N, D) float64 feature sums and sums of squares,
/// `seeded` (N,) bool, `pairs` (M, 2) int64 neighbouring pieces; merges by
/// `planner_core::regions`' rule and returns each piece's root (N,) int64. Releases the GIL.
#[pyfunction]
#[pyo3(signature = (counts, sums, squares, seeded, pairs, min_area, split, max_segments, var_floor))]
#[allow(clippy::too_many_arguments)]
pub fn merge_regions<'py>(
    py: Python<'py>,
    counts: &Bound<'py, PyAny>,
    sums: &Bound<'py, PyAny>,
    squares: &Bound<'py, PyAny>,
    seeded: &Bound<'py, PyAny>,
    pairs: &Bound<'py, PyAny>,
    min_area: f64,
    split: f64,
    max_segments: &Bound<'py, PyAny>,
    var_floor: f64,
) -> PyResult<Bound<'py, PyArray1<i64>>> {
    let max_segments: usize = args::int(max_segments, "max_segments", "a non-negative integer")?;
    let counts: PyReadonlyArray1<'py, f64> = counts.extract().map_err(|_| {
        PyTypeError::new_err("counts: expected a numpy array of dtype float64 and shape (N,)")
    })?;
    let n = counts.len();
    let table = |obj: &Bound<'py, PyAny>, arg: &str| -> PyResult<(Vec<f64>, usize)> {
        let a: PyReadonlyArray2<'py, f64> = obj.extract().map_err(|_| {
            PyTypeError::new_err(format!(
                "{arg}: expected a numpy array of dtype float64 and shape (N, D)"
            ))
        })?;
        let (rows, d) = (a.shape()[0], a.shape()[1]);
        if rows != n {
            return Err(PyValueError::new_err(format!(
                "{arg}: expected {n} rows (one per piece, as counts has), got {rows}"
            )));
        }
        Ok((a.as_array().iter().copied().collect(), d))
    };
    let (sums, d) = table(sums, "sums")?;
    let (squares, d2) = table(squares, "squares")?;
    if d2 != d {
        return Err(PyValueError::new_err(format!(
            "squares: expected {d} columns, as sums has, got {d2}"
        )));
    }
    let seeded: PyReadonlyArray1<'py, bool> = seeded.extract().map_err(|_| {
        PyTypeError::new_err("seeded: expected a numpy array of dtype bool and shape (N,)")
    })?;
    let pairs: PyReadonlyArray2<'py, i64> = pairs.extract().map_err(|_| {
        PyTypeError::new_err("pairs: expected a numpy array of dtype int64 and shape (M, 2)")
    })?;
    if pairs.shape()[1] != 2 {
        return Err(PyValueError::new_err(format!(
            "pairs: expected shape (M, 2), got {:?}",
            pairs.shape()
        )));
    }
    let mut pair_list = Vec::with_capacity(pairs.shape()[0]);
    for row in pairs.as_array().rows() {
        let (a, b) = (row[0], row[1]);
        if a < 0 || b < 0 || a as usize >= n || b as usize >= n {
            return Err(PyValueError::new_err(format!(
                "pairs: expected pieces 0..{n}, got ({a}, {b})"
            )));
        }
        pair_list.push((a as u32, b as u32));
    }
    let counts: Vec<f64> = counts.as_array().iter().copied().collect();
    let seeded: Vec<bool> = seeded.as_array().iter().copied().collect();
    let rule = planner_core::MergeRule {
        min_area,
        split,
        max_segments,
        var_floor,
    };
    let root = run_detached(py, || {
        let pieces = planner_core::Pieces {
            counts: &counts,
            sums: &sums,
            squares: &squares,
            dims: d,
            seeded: &seeded,
            pairs: &pair_list,
        };
        planner_core::merge_regions(&pieces, rule)
    })?;
    let out: Vec<i64> = root.into_iter().map(i64::from).collect();
    Ok(out.into_pyarray(py))
}
