//! Python classes `VehicleParams`, `HybridAStar`, `LocalPlan` and `LocalStats`, and the
//! `cluttered_window` scenario generator: the local planner.

use numpy::{IntoPyArray, PyArray2};
use planner_core::scenarios::cluttered_window as make_window;
use planner_core::{
    HybridAStar, HybridOptions, LocalPlan, LocalStats, OccupancyGrid, VehicleParams,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::{run_detached, to_pyerr};
use crate::grid::PyOccupancyGrid;
use std::sync::{Mutex, MutexGuard};

use crate::{args, arrays, int_arg, lock};

const COUNT: &str = "a non-negative integer below 2**64";
int_arg!(heading_bins_arg: Option<usize>, "heading_bins", COUNT);
int_arg!(steering_samples_arg: Option<usize>, "steering_samples", COUNT);
int_arg!(analytic_interval_arg: Option<usize>, "analytic_interval", COUNT);
int_arg!(max_expansions_arg: Option<usize>, "max_expansions", COUNT);
int_arg!(seed_arg: u64, "seed", "an integer from 0 to 2**64 - 1");

/// A pose (x, y, heading) as Python sees it.
type PoseTuple = (f64, f64, f64);

/// The vehicle: wheelbase, steering limit and rectangular footprint (metres, radians). Poses
/// are the rear axle's centre. A field left out (or None) takes the Rust core's default,
/// `VehicleParams.defaults()`: a two-seat side-by-side like the paper's Polaris RZR. Measure
/// your own vehicle and set them.
#[pyclass(name = "VehicleParams", module = "offroad._planner", frozen, eq)]
#[derive(Clone, Copy, PartialEq)]
pub struct PyVehicleParams {
    pub inner: VehicleParams,
}

#[pymethods]
impl PyVehicleParams {
    #[new]
    #[pyo3(signature = (wheelbase=None, max_steer=None, length=None, width=None, rear_overhang=None))]
    fn new(
        wheelbase: Option<f64>,
        max_steer: Option<f64>,
        length: Option<f64>,
        width: Option<f64>,
        rear_overhang: Option<f64>,
    ) -> PyResult<Self> {
        let d = VehicleParams::default();
        let inner = VehicleParams {
            wheelbase: wheelbase.unwrap_or(d.wheelbase),
            max_steer: max_steer.unwrap_or(d.max_steer),
            length: length.unwrap_or(d.length),
            width: width.unwrap_or(d.width),
            rear_overhang: rear_overhang.unwrap_or(d.rear_overhang),
        };
        inner.validate().map_err(to_pyerr)?;
        Ok(PyVehicleParams { inner })
    }

    /// The Rust core's default vehicle, field by field (what `VehicleParams()` builds).
    #[staticmethod]
    fn defaults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
        vehicle_dict(py, &VehicleParams::default())
    }

    #[getter]
    fn wheelbase(&self) -> f64 {
        self.inner.wheelbase
    }
    #[getter]
    fn max_steer(&self) -> f64 {
        self.inner.max_steer
    }
    #[getter]
    fn length(&self) -> f64 {
        self.inner.length
    }
    #[getter]
    fn width(&self) -> f64 {
        self.inner.width
    }
    #[getter]
    fn rear_overhang(&self) -> f64 {
        self.inner.rear_overhang
    }
    /// Smallest turning radius of the rear axle, `wheelbase / tan(max_steer)`, metres.
    #[getter]
    fn min_turning_radius(&self) -> f64 {
        self.inner.min_turning_radius()
    }
    /// Largest path curvature, 1 / `min_turning_radius`.
    #[getter]
    fn max_curvature(&self) -> f64 {
        self.inner.max_curvature()
    }

    fn __repr__(&self) -> String {
        let v = &self.inner;
        format!(
            "VehicleParams(wheelbase={}, max_steer={}, length={}, width={}, rear_overhang={})",
            v.wheelbase, v.max_steer, v.length, v.width, v.rear_overhang
        )
    }
}

/// Work done by one local search.
#[pyclass(name = "LocalStats", module = "offroad._planner", frozen, eq)]
#[derive(Clone, Copy, PartialEq)]
pub struct PyLocalStats {
    #[pyo3(get)]
    expansions: u64,
    #[pyo3(get)]
    nodes: u64,
    #[pyo3(get)]
    analytic_attempts: u64,
    #[pyo3(get)]
    analytic: bool,
    #[pyo3(get)]
    setup_seconds: f64,
    #[pyo3(get)]
    seconds: f64,
}

impl From<LocalStats> for PyLocalStats {
    fn from(s: LocalStats) -> Self {
        PyLocalStats {
            expansions: s.expansions,
            nodes: s.nodes,
            analytic_attempts: s.analytic_attempts,
            analytic: s.analytic,
            setup_seconds: s.setup_seconds,
            seconds: s.seconds,
        }
    }
}

#[pymethods]
impl PyLocalStats {
    fn __repr__(&self) -> String {
        format!(
            "LocalStats(expansions={}, nodes={}, analytic_attempts={}, analytic={}, setup_seconds={:.6}, seconds={:.6})",
            self.expansions,
            self.nodes,
            self.analytic_attempts,
            if self.analytic { "True" } else { "False" },
            self.setup_seconds,
            self.seconds
        )
    }
}

/// A local trajectory: `trajectory` (K, 4) float64 rows (x, y, heading, direction), the rear
/// axle's pose and the direction (+1 forward, -1 backward) of the motion to the next row,
/// evenly spaced along each run in one direction; the `goal` pose planned to; its `cost`
/// (metres, with penalties) and `length` (metres driven); and the search's `stats`.
#[pyclass(name = "LocalPlan", module = "offroad._planner", frozen)]
pub struct PyLocalPlan {
    #[pyo3(get)]
    trajectory: Py<PyArray2<f64>>,
    #[pyo3(get)]
    goal: (f64, f64, f64),
    #[pyo3(get)]
    cost: f64,
    #[pyo3(get)]
    length: f64,
    #[pyo3(get)]
    stats: PyLocalStats,
}

impl PyLocalPlan {
    fn new(py: Python<'_>, plan: LocalPlan) -> PyResult<Self> {
        let rows = plan.trajectory.len();
        let flat: Vec<f64> = plan.trajectory.into_iter().flatten().collect();
        let array = ndarray::Array2::from_shape_vec((rows, 4), flat)
            .map_err(|e| PyValueError::new_err(format!("trajectory: {e}")))?;
        Ok(PyLocalPlan {
            trajectory: array.into_pyarray(py).unbind(),
            goal: (plan.goal[0], plan.goal[1], plan.goal[2]),
            cost: plan.cost,
            length: plan.length,
            stats: plan.stats.into(),
        })
    }
}

#[pymethods]
impl PyLocalPlan {
    fn __repr__(&self, py: Python<'_>) -> String {
        format!(
            "LocalPlan(trajectory=<{} rows>, goal=({:.3}, {:.3}, {:.3}), cost={:.3}, length={:.3}, expansions={})",
            self.trajectory.bind(py).len().unwrap_or(0),
            self.goal.0,
            self.goal.1,
            self.goal.2,
            self.cost,
            self.length,
            self.stats.expansions
        )
    }
}

/// Hybrid A*: kinematically feasible local trajectories for `vehicle` on an occupancy grid.
///
/// `plan(grid, start, goal)` plans between two poses (x, y, heading) inside the box around
/// both grown by `window_margin`; `plan_along(grid, pose, path, window=40.0)` plans toward the
/// farthest point of a global path (cells, e.g. `DStarLite.plan().cells`) inside the `window`
/// x `window` metre square around the vehicle that its footprint can occupy. Both release the
/// GIL. No path is `NoPathError` with `reason` 'start_in_collision', 'goal_in_collision',
/// 'unreachable' or 'budget_exhausted'. Every keyword is an option of the search (see
/// `offroad.planner` for what each does); one left out (or None) takes the Rust core's
/// default, `HybridAStar.default_options()`, and `vehicle` the default `VehicleParams()`.
///
/// One planner may be shared between threads: its calls run one at a time, a call waiting,
/// with the GIL released, for the one before it to end.
#[pyclass(name = "HybridAStar", module = "offroad._planner", frozen)]
pub struct PyHybridAStar {
    inner: Mutex<HybridAStar>,
}

impl PyHybridAStar {
    fn lock(&self, py: Python<'_>) -> MutexGuard<'_, HybridAStar> {
        lock::lock(py, &self.inner)
    }
}

#[pymethods]
impl PyHybridAStar {
    #[new]
    #[pyo3(signature = (
        vehicle=None, *, heading_bins=None, steering_samples=None, primitive_length=None,
        allow_reverse=None, reverse_penalty=None, steer_penalty=None, steer_change_penalty=None,
        switch_penalty=None, obstacle_weight=None, obstacle_distance=None,
        unknown_is_obstacle=None, collision_step=None, goal_tolerance=None,
        heading_tolerance=None, analytic_interval=None, curve_heuristic_radius=None,
        heuristic_weight=None, max_expansions=None, time_limit=None, sample_spacing=None,
        window_margin=None, goal_clearance=None,
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        vehicle: Option<PyRef<'_, PyVehicleParams>>,
        #[pyo3(from_py_with = heading_bins_arg)] heading_bins: Option<usize>,
        #[pyo3(from_py_with = steering_samples_arg)] steering_samples: Option<usize>,
        primitive_length: Option<f64>,
        allow_reverse: Option<bool>,
        reverse_penalty: Option<f64>,
        steer_penalty: Option<f64>,
        steer_change_penalty: Option<f64>,
        switch_penalty: Option<f64>,
        obstacle_weight: Option<f64>,
        obstacle_distance: Option<f64>,
        unknown_is_obstacle: Option<bool>,
        collision_step: Option<f64>,
        goal_tolerance: Option<f64>,
        heading_tolerance: Option<f64>,
        #[pyo3(from_py_with = analytic_interval_arg)] analytic_interval: Option<usize>,
        curve_heuristic_radius: Option<f64>,
        heuristic_weight: Option<f64>,
        #[pyo3(from_py_with = max_expansions_arg)] max_expansions: Option<usize>,
        time_limit: Option<f64>,
        sample_spacing: Option<f64>,
        window_margin: Option<f64>,
        goal_clearance: Option<f64>,
    ) -> PyResult<Self> {
        let d = HybridOptions::default();
        let options = HybridOptions {
            heading_bins: heading_bins.unwrap_or(d.heading_bins),
            steering_samples: steering_samples.unwrap_or(d.steering_samples),
            primitive_length: primitive_length.or(d.primitive_length),
            allow_reverse: allow_reverse.unwrap_or(d.allow_reverse),
            reverse_penalty: reverse_penalty.unwrap_or(d.reverse_penalty),
            steer_penalty: steer_penalty.unwrap_or(d.steer_penalty),
            steer_change_penalty: steer_change_penalty.unwrap_or(d.steer_change_penalty),
            switch_penalty: switch_penalty.unwrap_or(d.switch_penalty),
            obstacle_weight: obstacle_weight.unwrap_or(d.obstacle_weight),
            obstacle_distance: obstacle_distance.unwrap_or(d.obstacle_distance),
            unknown_is_obstacle: unknown_is_obstacle.unwrap_or(d.unknown_is_obstacle),
            collision_step: collision_step.unwrap_or(d.collision_step),
            goal_tolerance: goal_tolerance.or(d.goal_tolerance),
            heading_tolerance: heading_tolerance.unwrap_or(d.heading_tolerance),
            analytic_interval: analytic_interval.unwrap_or(d.analytic_interval),
            curve_heuristic_radius: curve_heuristic_radius.or(d.curve_heuristic_radius),
            heuristic_weight: heuristic_weight.unwrap_or(d.heuristic_weight),
            max_expansions: max_expansions.unwrap_or(d.max_expansions),
            time_limit: time_limit.unwrap_or(d.time_limit),
            sample_spacing: sample_spacing.unwrap_or(d.sample_spacing),
            window_margin: window_margin.unwrap_or(d.window_margin),
            goal_clearance: goal_clearance.unwrap_or(d.goal_clearance),
        };
        let vehicle = vehicle.map_or_else(VehicleParams::default, |v| v.inner);
        let inner = HybridAStar::new(vehicle, options).map_err(to_pyerr)?;
        Ok(PyHybridAStar {
            inner: Mutex::new(inner),
        })
    }

    /// The Rust core's default options, by name (what `HybridAStar().options` reports).
    #[staticmethod]
    fn default_options(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
        options_dict(py, &HybridOptions::default())
    }

    /// Plans from pose `start` to pose `goal` (x, y, heading); returns a `LocalPlan`.
    fn plan(
        &self,
        py: Python<'_>,
        grid: &Bound<'_, PyOccupancyGrid>,
        start: &Bound<'_, PyAny>,
        goal: &Bound<'_, PyAny>,
    ) -> PyResult<PyLocalPlan> {
        let (start, goal) = (args::pose(start, "start")?, args::pose(goal, "goal")?);
        let mut inner = self.lock(py);
        let inner = &mut *inner;
        let g = args::grid(py, grid);
        let g: &OccupancyGrid = &g;
        let plan = run_detached(py, || inner.plan(g, start, goal))?;
        PyLocalPlan::new(py, plan)
    }

    /// Plans from `pose` toward the global `path` ((M, 2) integer cells (ix, iy)) inside the
    /// `window` x `window` metre square centred on the pose; returns a `LocalPlan` whose
    /// `goal` is the local goal chosen on the path.
    #[pyo3(signature = (grid, pose, path, window=40.0))]
    fn plan_along(
        &self,
        py: Python<'_>,
        grid: &Bound<'_, PyOccupancyGrid>,
        pose: &Bound<'_, PyAny>,
        path: &Bound<'_, PyAny>,
        window: f64,
    ) -> PyResult<PyLocalPlan> {
        let pose = args::pose(pose, "pose")?;
        let path = arrays::cells(path, "path")?;
        let mut inner = self.lock(py);
        let inner = &mut *inner;
        let g = args::grid(py, grid);
        let g: &OccupancyGrid = &g;
        let plan = run_detached(py, || inner.plan_along(g, pose, &path, window))?;
        PyLocalPlan::new(py, plan)
    }

    /// Whether the footprint at `pose` meets an obstacle of `grid` (exactly, with no margin;
    /// outside the grid counts as an obstacle, UNKNOWN cells as `unknown_is_obstacle` says).
    fn collides(
        &self,
        py: Python<'_>,
        grid: &Bound<'_, PyOccupancyGrid>,
        pose: &Bound<'_, PyAny>,
    ) -> PyResult<bool> {
        let pose = args::pose(pose, "pose")?;
        let inner = self.lock(py);
        let inner = &*inner;
        let g = args::grid(py, grid);
        let g: &OccupancyGrid = &g;
        run_detached(py, || inner.collides(g, pose))
    }

    /// The work of the last `plan` or `plan_along`, whether it found a path or not (a failed
    /// search's expansions and seconds: out of budget, or out of room).
    #[getter]
    fn last_stats(&self, py: Python<'_>) -> PyLocalStats {
        self.lock(py).last_stats().into()
    }

    #[getter]
    fn vehicle(&self, py: Python<'_>) -> PyVehicleParams {
        PyVehicleParams {
            inner: self.lock(py).vehicle(),
        }
    }

    /// Every option of the search, by name.
    #[getter]
    fn options<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let options = self.lock(py).options();
        options_dict(py, &options)
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        format!("HybridAStar(vehicle={})", self.vehicle(py).__repr__())
    }
}

/// The fields of `v`, by name.
fn vehicle_dict<'py>(py: Python<'py>, v: &VehicleParams) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("wheelbase", v.wheelbase)?;
    d.set_item("max_steer", v.max_steer)?;
    d.set_item("length", v.length)?;
    d.set_item("width", v.width)?;
    d.set_item("rear_overhang", v.rear_overhang)?;
    Ok(d)
}

/// The options `o`, by name.
fn options_dict<'py>(py: Python<'py>, o: &HybridOptions) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("heading_bins", o.heading_bins)?;
    d.set_item("steering_samples", o.steering_samples)?;
    d.set_item("primitive_length", o.primitive_length)?;
    d.set_item("allow_reverse", o.allow_reverse)?;
    d.set_item("reverse_penalty", o.reverse_penalty)?;
    d.set_item("steer_penalty", o.steer_penalty)?;
    d.set_item("steer_change_penalty", o.steer_change_penalty)?;
    d.set_item("switch_penalty", o.switch_penalty)?;
    d.set_item("obstacle_weight", o.obstacle_weight)?;
    d.set_item("obstacle_distance", o.obstacle_distance)?;
    d.set_item("unknown_is_obstacle", o.unknown_is_obstacle)?;
    d.set_item("collision_step", o.collision_step)?;
    d.set_item("goal_tolerance", o.goal_tolerance)?;
    d.set_item("heading_tolerance", o.heading_tolerance)?;
    d.set_item("analytic_interval", o.analytic_interval)?;
    d.set_item("curve_heuristic_radius", o.curve_heuristic_radius)?;
    d.set_item("heuristic_weight", o.heuristic_weight)?;
    d.set_item("max_expansions", o.max_expansions)?;
    d.set_item("time_limit", o.time_limit)?;
    d.set_item("sample_spacing", o.sample_spacing)?;
    d.set_item("window_margin", o.window_margin)?;
    d.set_item("goal_clearance", o.goal_clearance)?;
    Ok(d)
}

/// The seeded benchmark scenario `seed`: a 40 m x 40 m window of 0.2 m cells with rocks and
/// trees, and a query (start, goal) known to be feasible for `vehicle`.
#[pyfunction]
#[pyo3(signature = (seed, vehicle=None))]
pub fn cluttered_window(
    py: Python<'_>,
    #[pyo3(from_py_with = seed_arg)] seed: u64,
    vehicle: Option<PyRef<'_, PyVehicleParams>>,
) -> PyResult<(Py<PyOccupancyGrid>, PoseTuple, PoseTuple)> {
    let vehicle = vehicle.map_or_else(VehicleParams::default, |v| v.inner);
    let s = run_detached(py, || make_window(seed, &vehicle))?;
    let grid = Py::new(py, PyOccupancyGrid::new_from(s.grid))?;
    let t = |p: [f64; 3]| (p[0], p[1], p[2]);
    Ok((grid, t(s.start), t(s.goal)))
}
