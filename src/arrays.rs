//! numpy arrays in: dtype and shape checks that name the argument, and zero-copy views.

use numpy::{
    dtype, Element, PyArrayDescrMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

/// The array behind `obj`, or a TypeError saying what `arg` should have been.
fn untyped<'a, 'py>(
    obj: &'a Bound<'py, PyAny>,
    arg: &str,
    expected: &str,
) -> PyResult<&'a Bound<'py, PyUntypedArray>> {
    obj.cast::<PyUntypedArray>().map_err(|_| {
        let kind = obj
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_else(|_| "?".into());
        PyTypeError::new_err(format!(
            "{arg}: expected a numpy array {expected}, got {kind}"
        ))
    })
}

fn describe(arr: &Bound<'_, PyUntypedArray>) -> String {
    let dt = arr
        .dtype()
        .str()
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "?".into());
    let dims: Vec<String> = arr.shape().iter().map(|d| d.to_string()).collect();
    let shape = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    format!("dtype {dt} and shape {shape}")
}

fn is<T: Element>(arr: &Bound<'_, PyUntypedArray>) -> bool {
    arr.dtype().is_equiv_to(&dtype::<T>(arr.py()))
}

fn check_ndim(
    arr: &Bound<'_, PyUntypedArray>,
    ndim: usize,
    arg: &str,
    expected: &str,
) -> PyResult<()> {
    if arr.ndim() != ndim {
        return Err(PyValueError::new_err(format!(
            "{arg}: expected an array {expected}, got {}",
            describe(arr)
        )));
    }
    Ok(())
}

fn extract<'py, T>(obj: &Bound<'py, PyAny>, arg: &str) -> PyResult<T>
where
    T: for<'a> FromPyObject<'a, 'py, Error = PyErr>,
{
    obj.extract::<T>()
        .map_err(|e| PyValueError::new_err(format!("{arg}: cannot read the array: {e}")))
}

/// A 2-D float array, f32 or f64, viewed without copying.
pub enum Floats2<'py> {
    F32(PyReadonlyArray2<'py, f32>),
    F64(PyReadonlyArray2<'py, f64>),
}

impl<'py> Floats2<'py> {
    /// `obj` as a 2-D float32/float64 array whose second axis has one of `cols` lengths.
    pub fn extract(obj: &Bound<'py, PyAny>, arg: &str, cols: &[usize]) -> PyResult<Self> {
        let shape = match cols {
            [c] => format!("(N, {c})"),
            _ => format!(
                "(N, {})",
                cols.iter()
                    .map(|c| c.to_string())
                    .collect::<Vec<_>>()
                    .join(" or ")
            ),
        };
        let expected = format!("of dtype float32 or float64 and shape {shape}");
        let arr = untyped(obj, arg, &expected)?;
        check_ndim(arr, 2, arg, &expected)?;
        if !cols.contains(&arr.shape()[1]) {
            return Err(PyValueError::new_err(format!(
                "{arg}: expected an array {expected}, got {}",
                describe(arr)
            )));
        }
        if is::<f32>(arr) {
            Ok(Floats2::F32(extract(obj, arg)?))
        } else if is::<f64>(arr) {
            Ok(Floats2::F64(extract(obj, arg)?))
        } else {
            Err(PyTypeError::new_err(format!(
                "{arg}: expected an array {expected}, got {}",
                describe(arr)
            )))
        }
    }
}

/// A 1-D array of labels: bool or any integer type, viewed without copying.
pub enum Labels<'py> {
    Bool(PyReadonlyArray1<'py, bool>),
    U8(PyReadonlyArray1<'py, u8>),
    I8(PyReadonlyArray1<'py, i8>),
    U16(PyReadonlyArray1<'py, u16>),
    I16(PyReadonlyArray1<'py, i16>),
    U32(PyReadonlyArray1<'py, u32>),
    I32(PyReadonlyArray1<'py, i32>),
    U64(PyReadonlyArray1<'py, u64>),
    I64(PyReadonlyArray1<'py, i64>),
}

/// Runs `$body` with `$l` bound to the typed label array inside `$labels`.
#[macro_export]
macro_rules! each_label {
    ($labels:expr, $l:ident => $body:expr) => {
        match $labels {
            Labels::Bool($l) => $body,
            Labels::U8($l) => $body,
            Labels::I8($l) => $body,
            Labels::U16($l) => $body,
            Labels::I16($l) => $body,
            Labels::U32($l) => $body,
            Labels::I32($l) => $body,
            Labels::U64($l) => $body,
            Labels::I64($l) => $body,
        }
    };
}

impl<'py> Labels<'py> {
    pub fn extract(obj: &Bound<'py, PyAny>, arg: &str) -> PyResult<Self> {
        let expected = "of shape (N,) and dtype bool or integer (0 drivable, 1 not drivable)";
        let arr = untyped(obj, arg, expected)?;
        check_ndim(arr, 1, arg, expected)?;
        macro_rules! pick {
            ($($t:ty => $v:ident),*) => {
                $(if is::<$t>(arr) { return Ok(Labels::$v(extract(obj, arg)?)); })*
            };
        }
        pick!(bool => Bool, u8 => U8, i8 => I8, u16 => U16, i16 => I16, u32 => U32, i32 => I32,
              u64 => U64, i64 => I64);
        Err(PyTypeError::new_err(format!(
            "{arg}: expected an array {expected}, got {}",
            describe(arr)
        )))
    }
}

/// Cells given as an (M, 2) integer array of (ix, iy), copied into pairs (cell lists are short).
pub fn cells(obj: &Bound<'_, PyAny>, arg: &str) -> PyResult<Vec<[i64; 2]>> {
    let expected = "of shape (M, 2) holding integer (ix, iy) cells";
    let arr = untyped(obj, arg, expected)?;
    check_ndim(arr, 2, arg, expected)?;
    if arr.shape()[1] != 2 {
        return Err(PyValueError::new_err(format!(
            "{arg}: expected an array {expected}, got {}",
            describe(arr)
        )));
    }
    macro_rules! pick {
        ($($t:ty),*) => {
            $(if is::<$t>(arr) {
                let a: PyReadonlyArray2<'_, $t> = extract(obj, arg)?;
                return a.as_array().rows().into_iter().map(|r| {
                    match (i64::try_from(r[0]), i64::try_from(r[1])) {
                        (Ok(x), Ok(y)) => Ok([x, y]),
                        _ => Err(PyValueError::new_err(format!(
                            "{arg}: cell ({}, {}) does not fit in a 64-bit index", r[0], r[1]))),
                    }
                }).collect();
            })*
        };
    }
    pick!(i64, i32, i16, i8, u64, u32, u16, u8);
    Err(PyTypeError::new_err(format!(
        "{arg}: expected an array {expected}, got {}",
        describe(arr)
    )))
}

/// A 2-D uint8 array (a grid of cell values).
pub fn grid_values<'py>(obj: &Bound<'py, PyAny>, arg: &str) -> PyResult<PyReadonlyArray2<'py, u8>> {
    let expected = "of dtype uint8 and shape (height, width)";
    let arr = untyped(obj, arg, expected)?;
    check_ndim(arr, 2, arg, expected)?;
    if !is::<u8>(arr) {
        return Err(PyTypeError::new_err(format!(
            "{arg}: expected an array {expected}, got {} (convert with .astype(numpy.uint8))",
            describe(arr)
        )));
    }
    extract(obj, arg)
}

/// Costs as a float32 or float64 array of `ndim` dimensions (the shape is the caller's to
/// check), copied into f32 row by row (float64 values are rounded to the nearest f32; ones too
/// large for f32 become infinite, which the core refuses naming the cell).
pub fn costs(obj: &Bound<'_, PyAny>, arg: &str, ndim: usize) -> PyResult<(Vec<usize>, Vec<f32>)> {
    let expected = if ndim == 1 {
        "of dtype float32 or float64 and shape (M,)"
    } else {
        "of dtype float32 or float64 and shape (height, width)"
    };
    let arr = untyped(obj, arg, expected)?;
    check_ndim(arr, ndim, arg, expected)?;
    let shape = arr.shape().to_vec();
    if is::<f32>(arr) {
        let a: numpy::PyReadonlyArrayDyn<'_, f32> = extract(obj, arg)?;
        return Ok((shape, a.as_array().iter().copied().collect()));
    }
    if is::<f64>(arr) {
        let a: numpy::PyReadonlyArrayDyn<'_, f64> = extract(obj, arg)?;
        return Ok((shape, a.as_array().iter().map(|&v| v as f32).collect()));
    }
    Err(PyTypeError::new_err(format!(
        "{arg}: expected an array {expected}, got {}",
        describe(arr)
    )))
}

/// `obj` as a read-only 1-D numpy array of `T` (`dtype` names it in the error).
pub fn vector<'py, T: numpy::Element>(
    obj: &Bound<'py, PyAny>,
    arg: &str,
    dtype: &str,
) -> PyResult<PyReadonlyArray1<'py, T>> {
    obj.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "{arg}: expected a numpy array of dtype {dtype} and shape (N,)"
        ))
    })
}

/// The elements of `a`, which must be contiguous.
pub fn contiguous<'a, T: numpy::Element>(
    a: &'a PyReadonlyArray1<'_, T>,
    arg: &str,
) -> PyResult<&'a [T]> {
    a.as_slice()
        .map_err(|_| PyValueError::new_err(format!("{arg}: expected a contiguous array")))
}

/// `objs` as read-only float32 vectors (`names` name them in the errors).
pub fn float32_vectors<'py>(
    objs: &[&Bound<'py, PyAny>],
    names: &[&str],
) -> PyResult<Vec<PyReadonlyArray1<'py, f32>>> {
    objs.iter()
        .zip(names)
        .map(|(obj, name)| vector::<f32>(obj, name, "float32"))
        .collect()
}

/// The elements of each of `arrays`, which must be contiguous (`names` name them).
pub fn slices<'a>(
    arrays: &'a [PyReadonlyArray1<'_, f32>],
    names: &[&str],
) -> PyResult<Vec<&'a [f32]>> {
    arrays
        .iter()
        .zip(names)
        .map(|(arr, name)| contiguous(arr, name))
        .collect()
}
