//! Python classes `DStarLite`, `Plan` and `SearchStats`: the incremental global planner.

use numpy::{IntoPyArray, PyArray2};
use planner_core::{DStarLite, DStarOptions, OccupancyGrid};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use std::sync::{Mutex, MutexGuard};

use crate::errors::{run_detached, to_pyerr};
use crate::grid::{pairs_to_array, PyOccupancyGrid};
use crate::{args, arrays, lock};

/// Work done by D* Lite searches: vertices expanded and queue operations (insertions, removals
/// of the top or of another entry, keys changed in place).
#[pyclass(name = "SearchStats", module = "offroad._planner", frozen, eq)]
#[derive(Clone, Copy, PartialEq)]
pub struct PySearchStats {
    #[pyo3(get)]
    expanded: u64,
    #[pyo3(get)]
    queue_pushes: u64,
    #[pyo3(get)]
    queue_pops: u64,
    #[pyo3(get)]
    queue_updates: u64,
}

impl From<planner_core::SearchStats> for PySearchStats {
    fn from(s: planner_core::SearchStats) -> Self {
        PySearchStats {
            expanded: s.expanded,
            queue_pushes: s.queue_pushes,
            queue_pops: s.queue_pops,
            queue_updates: s.queue_updates,
        }
    }
}

#[pymethods]
impl PySearchStats {
    fn __repr__(&self) -> String {
        format!(
            "SearchStats(expanded={}, queue_pushes={}, queue_pops={}, queue_updates={})",
            self.expanded, self.queue_pushes, self.queue_pops, self.queue_updates
        )
    }
}

/// A planned path: `cells` (K, 2) int64 (ix, iy) from the start to the goal, its `cost` in
/// metres, and the `stats` of the search that made it. Unpacks as `cells, cost = plan`.
#[pyclass(name = "Plan", module = "offroad._planner", frozen)]
pub struct PyPlan {
    #[pyo3(get)]
    cells: Py<PyArray2<i64>>,
    #[pyo3(get)]
    cost: f64,
    #[pyo3(get)]
    stats: PySearchStats,
}

#[pymethods]
impl PyPlan {
    /// Vertices the search expanded (`stats.expanded`).
    #[getter]
    fn expanded(&self) -> u64 {
        self.stats.expanded
    }

    fn __iter__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let pair = PyTuple::new(
            py,
            [
                self.cells.clone_ref(py).into_any(),
                self.cost.into_pyobject(py)?.into_any().unbind(),
            ],
        )?;
        Ok(pair.try_iter()?.into_any())
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        format!(
            "Plan(cells=<{} cells>, cost={}, expanded={})",
            self.cells.bind(py).len().unwrap_or(0),
            self.cost,
            self.stats.expanded
        )
    }
}

/// Incremental D* Lite from `start` to `goal` (cells (ix, iy)) over `grid`'s cells.
///
/// The planner keeps its own copy of the cells, taken now; `update(cells)` re-reads the listed
/// cells from the same grid (e.g. a `voxelize` report's `changed_cells`), `move_start(cell)`
/// moves the robot, and the next `plan()` repairs the previous search. `set_goal(cell)` starts a
/// new search. 8-connected moves cost `cell_size` straight and `sqrt(2) * cell_size`
/// diagonally, times `unknown_cost` when entering an UNKNOWN cell (from 1 to
/// `2**40 / (sqrt(2) * width * height)`, so that path costs neither overflow nor lose free
/// moves to rounding; ValueError otherwise) plus the cell's cost (`costs`, an (H, W) float
/// array, each cost finite and >= 0, default 0; `set_costs(cells, costs)` changes them and
/// repairs the search): a cost map's layer, such as obstacles' inflation, so that paths keep
/// away from what costs; OCCUPIED cells cannot be entered; a diagonal move may not pass an OCCUPIED side cell unless
/// `allow_corner_cutting`. The heuristic is the Euclidean distance.
///
/// One planner may be shared between threads: its calls run one at a time, a call waiting,
/// with the GIL released, for the one before it to end.
#[pyclass(name = "DStarLite", module = "offroad._planner", frozen)]
pub struct PyDStarLite {
    grid: Py<PyOccupancyGrid>,
    inner: Mutex<DStarLite>,
}

impl PyDStarLite {
    fn lock(&self, py: Python<'_>) -> MutexGuard<'_, DStarLite> {
        lock::lock(py, &self.inner)
    }
}

#[pymethods]
impl PyDStarLite {
    #[new]
    #[pyo3(signature = (grid, start, goal, *, unknown_cost=1.0, allow_corner_cutting=false, costs=None))]
    fn new(
        py: Python<'_>,
        grid: &Bound<'_, PyOccupancyGrid>,
        start: &Bound<'_, PyAny>,
        goal: &Bound<'_, PyAny>,
        unknown_cost: f64,
        allow_corner_cutting: bool,
        costs: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let (start, goal) = (args::cell(start, "start")?, args::cell(goal, "goal")?);
        let options = DStarOptions {
            unknown_cost,
            allow_corner_cutting,
        };
        let g = args::grid(py, grid);
        let g: &OccupancyGrid = &g;
        let layer = match costs {
            None => None,
            Some(c) => {
                let (shape, values) = arrays::costs(c, "costs", 2)?;
                if shape != [g.height(), g.width()] {
                    return Err(PyValueError::new_err(format!(
                        "costs: expected an array of the grid's shape ({}, {}), got shape ({}, {})",
                        g.height(),
                        g.width(),
                        shape[0],
                        shape[1]
                    )));
                }
                Some(values)
            }
        };
        let inner = run_detached(py, || {
            DStarLite::new_with_costs(g, layer.as_deref(), start, goal, options)
        })?;
        Ok(PyDStarLite {
            grid: grid.clone().unbind(),
            inner: Mutex::new(inner),
        })
    }

    /// Repairs (the first time: computes) the search and returns the `Plan` from the start to
    /// the goal, with the GIL released. NoPathError (with a `reason`) when there is none.
    fn plan(&self, py: Python<'_>) -> PyResult<PyPlan> {
        let mut inner = self.lock(py);
        let inner = &mut *inner;
        let plan = run_detached(py, || inner.plan())?;
        Ok(PyPlan {
            cells: pairs_to_array(plan.cells).into_pyarray(py).unbind(),
            cost: plan.cost,
            stats: plan.stats.into(),
        })
    }

    /// Re-reads `cells` ((M, 2) integer (ix, iy), e.g. `voxelize(...).changed_cells`) from the
    /// grid and updates the search. Every cell is checked first: on error nothing changes.
    /// Returns how many of them changed class (free, unknown or occupied) for the planner.
    fn update(&self, py: Python<'_>, cells: &Bound<'_, PyAny>) -> PyResult<usize> {
        let cells = arrays::cells(cells, "cells")?;
        let mut inner = self.lock(py);
        let inner = &mut *inner;
        let grid = self.grid.bind(py);
        let g = args::grid(py, grid);
        let g: &OccupancyGrid = &g;
        run_detached(py, || inner.update(g, &cells))
    }

    /// Sets the cost layer's values of `cells` ((M, 2) integer (ix, iy)) to `costs` ((M,)
    /// float32 or float64, each finite and >= 0: extra cost per metre of entering the cell) and
    /// repairs the search; returns how many changed. All or nothing.
    fn set_costs(
        &self,
        py: Python<'_>,
        cells: &Bound<'_, PyAny>,
        costs: &Bound<'_, PyAny>,
    ) -> PyResult<usize> {
        let cells = arrays::cells(cells, "cells")?;
        let (_, costs) = arrays::costs(costs, "costs", 1)?;
        let mut inner = self.lock(py);
        let inner = &mut *inner;
        run_detached(py, || inner.set_costs(&cells, &costs))
    }

    /// The cost layer's value at `cell` (ix, iy).
    fn cost_at(&self, py: Python<'_>, cell: &Bound<'_, PyAny>) -> PyResult<f32> {
        let cell = args::cell(cell, "cell")?;
        self.lock(py).cost_at(cell).ok_or_else(|| {
            PyValueError::new_err(format!(
                "cell: expected a cell (ix, iy) inside the grid, got ({}, {})",
                cell[0], cell[1]
            ))
        })
    }

    /// Moves the robot to `cell` (ix, iy), inside the grid and not occupied for the planner.
    fn move_start(&self, py: Python<'_>, cell: &Bound<'_, PyAny>) -> PyResult<()> {
        let cell = args::cell(cell, "cell")?;
        self.lock(py).move_start(cell).map_err(to_pyerr)
    }

    /// Sets a new goal `cell` (ix, iy), inside the grid and not occupied for the planner, and
    /// starts a new search.
    fn set_goal(&self, py: Python<'_>, cell: &Bound<'_, PyAny>) -> PyResult<()> {
        let cell = args::cell(cell, "cell")?;
        self.lock(py).set_goal(cell).map_err(to_pyerr)
    }

    #[getter]
    fn start(&self, py: Python<'_>) -> (i64, i64) {
        let [x, y] = self.lock(py).start();
        (x, y)
    }
    #[getter]
    fn goal(&self, py: Python<'_>) -> (i64, i64) {
        let [x, y] = self.lock(py).goal();
        (x, y)
    }
    /// The grid that `update` reads.
    #[getter]
    fn grid(&self, py: Python<'_>) -> Py<PyOccupancyGrid> {
        self.grid.clone_ref(py)
    }
    #[getter]
    fn unknown_cost(&self, py: Python<'_>) -> f64 {
        self.lock(py).options().unknown_cost
    }
    #[getter]
    fn allow_corner_cutting(&self, py: Python<'_>) -> bool {
        self.lock(py).options().allow_corner_cutting
    }
    /// The work of the last `plan()`, counted from the end of the one before it (so the queue
    /// operations of `update` and of the start's moves count toward the repair they prepare).
    #[getter]
    fn stats(&self, py: Python<'_>) -> PySearchStats {
        self.lock(py).stats().into()
    }
    /// All the work since the planner was made.
    #[getter]
    fn total_stats(&self, py: Python<'_>) -> PySearchStats {
        self.lock(py).total_stats().into()
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        let inner = self.lock(py);
        let ([sx, sy], [gx, gy]) = (inner.start(), inner.goal());
        let o = inner.options();
        format!(
            "DStarLite(<{} x {} grid>, start=({sx}, {sy}), goal=({gx}, {gy}), unknown_cost={}, allow_corner_cutting={})",
            inner.width(),
            inner.height(),
            o.unknown_cost,
            if o.allow_corner_cutting { "True" } else { "False" }
        )
    }
}
