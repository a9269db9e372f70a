//! Small Python arguments in: cells (ix, iy) and poses (x, y, heading) given as any short
//! sequence, and borrowing a grid, each error naming the argument.

use pyo3::exceptions::{PyOverflowError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyInt, PyString};

use std::sync::MutexGuard;

use planner_core::OccupancyGrid;

use crate::grid::PyOccupancyGrid;

/// `repr(obj)`, or "?" when it fails.
pub fn repr(obj: &Bound<'_, PyAny>) -> String {
    obj.repr()
        .map(|r| r.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// The items of `obj` when it is a sequence (not a string or bytes) of exactly `n` of them.
fn exactly<'py>(obj: &Bound<'py, PyAny>, n: usize) -> Option<Vec<Bound<'py, PyAny>>> {
    if obj.is_instance_of::<PyString>() || obj.is_instance_of::<PyBytes>() {
        return None;
    }
    let items: Vec<Bound<'py, PyAny>> = obj
        .try_iter()
        .ok()?
        .take(n + 1)
        .collect::<PyResult<_>>()
        .ok()?;
    (items.len() == n).then_some(items)
}

/// A cell (ix, iy) given as any pair of integers (a tuple, a list, a numpy row such as
/// `path[10]`): TypeError for anything else, ValueError for an integer beyond 64 bits.
pub fn cell(obj: &Bound<'_, PyAny>, arg: &str) -> PyResult<[i64; 2]> {
    let wrong = || {
        PyTypeError::new_err(format!(
            "{arg}: expected a cell (ix, iy) of two integers, got {}",
            repr(obj)
        ))
    };
    let items = exactly(obj, 2).ok_or_else(wrong)?;
    let mut cell = [0i64; 2];
    for (c, item) in cell.iter_mut().zip(&items) {
        *c = match item.extract::<i64>() {
            Ok(v) => v,
            Err(_) if item.is_instance_of::<PyInt>() => {
                return Err(PyValueError::new_err(format!(
                    "{arg}: expected a cell inside the grid, got {}",
                    repr(obj)
                )))
            }
            Err(_) => return Err(wrong()),
        };
    }
    Ok(cell)
}

/// A pose (x, y, heading) given as any sequence of three numbers (a tuple, a list, a numpy row
/// such as `trajectory[-1, :3]`): TypeError for anything else. Finiteness is checked by the
/// core, which names the argument.
pub fn pose(obj: &Bound<'_, PyAny>, arg: &str) -> PyResult<[f64; 3]> {
    let wrong = || {
        PyTypeError::new_err(format!(
            "{arg}: expected a pose (x, y, heading) of three numbers, got {}",
            repr(obj)
        ))
    };
    let items = exactly(obj, 3).ok_or_else(wrong)?;
    let mut pose = [0.0; 3];
    for (p, item) in pose.iter_mut().zip(&items) {
        *p = item.extract::<f64>().map_err(|_| wrong())?;
    }
    Ok(pose)
}

/// The integer `obj` as a `T`: ValueError naming `arg` and `expected` for an integer outside
/// `T`'s range (pyo3's own conversion says OverflowError and names nothing), TypeError for
/// anything that is not an integer. Python's and numpy's integers are accepted, as is anything
/// with `__index__`.
pub fn int<T>(obj: &Bound<'_, PyAny>, arg: &str, expected: &str) -> PyResult<T>
where
    T: TryFrom<i64> + TryFrom<u64>,
{
    let out_of_range =
        || PyValueError::new_err(format!("{arg}: expected {expected}, got {}", repr(obj)));
    match obj.extract::<i64>() {
        Ok(v) => T::try_from(v).map_err(|_| out_of_range()),
        Err(signed) => match obj.extract::<u64>() {
            Ok(v) => T::try_from(v).map_err(|_| out_of_range()),
            Err(_) if signed.is_instance_of::<PyOverflowError>(obj.py()) => Err(out_of_range()),
            Err(_) => Err(PyTypeError::new_err(format!(
                "{arg}: expected {expected}, got {}",
                repr(obj)
            ))),
        },
    }
}

/// Defines `fn $name(obj) -> PyResult<$t>` reading the integer argument `$arg` with `args::int`, for
/// `#[pyo3(from_py_with = $name)]`; with `Option<$t>`, Python's None is None.
#[macro_export]
macro_rules! int_arg {
    ($name:ident: Option<$t:ty>, $arg:literal, $expected:expr) => {
        fn $name(obj: &Bound<'_, PyAny>) -> PyResult<Option<$t>> {
            if obj.is_none() {
                return Ok(None);
            }
            $crate::args::int(obj, $arg, $expected).map(Some)
        }
    };
    ($name:ident: $t:ty, $arg:literal, $expected:expr) => {
        fn $name(obj: &Bound<'_, PyAny>) -> PyResult<$t> {
            $crate::args::int(obj, $arg, $expected)
        }
    };
}

/// The grid behind `grid`, once no other call holds it (waiting with the GIL released).
pub fn grid<'a>(
    py: Python<'_>,
    grid: &'a Bound<'_, PyOccupancyGrid>,
) -> MutexGuard<'a, OccupancyGrid> {
    grid.get().lock(py)
}
