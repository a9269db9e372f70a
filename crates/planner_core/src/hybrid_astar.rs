//! Hybrid A* (Dolgov et al. 2008): a kinematically feasible local trajectory for the vehicle
//! through a window of the occupancy grid, between two poses or toward the farthest reachable
//! point of the global path inside a moving window.
//!
//! - States are continuous poses of the rear axle `(x, y, heading)`; the closed set is keyed by
//!   (cell, heading bin), and a state reaching a key first (or more cheaply) owns it.
//! - Successors are arcs of `primitive_length` at `steering_samples` steering angles from full
//!   left to full right, forward and (if `allow_reverse`) backward.
//! - Cost: arc length (times `reverse_penalty` backwards), plus `steer_penalty` per metre at
//!   full lock (in proportion to the steering angle), `steer_change_penalty` per full-lock change
//!   of steering, `switch_penalty` per change of direction, and optionally `obstacle_weight`
//!   per metre driven closer than `obstacle_distance` to an obstacle (from the distance
//!   transform), all in metres.
//! - Heuristic: the larger of the Reeds-Shepp (or, forward only, Dubins) length, which ignores
//!   obstacles, and an 8-connected Dijkstra distance from the goal over the window, which
//!   respects them: it is the distance of the footprint's centre, with the cells blocked
//!   where no free pose can have its centre (closer than half the width to an obstacle), so
//!   gaps too narrow for the vehicle are closed. Dial's bucket queue computes it exactly in
//!   linear time. The curve
//!   length is computed within `curve_heuristic_radius` of the goal; farther out the Dijkstra
//!   distance, which is at least the straight-line distance, is used alone.
//! - The open set is ordered by `g + heuristic_weight * h` (weighted A*, 1.3 by default).
//! - Analytic expansion: every few expansions (every one when near the goal) the curve straight
//!   to the goal is tried and accepted when its swept footprint is free.
//! - Budget: `max_expansions` and `time_limit`; when either runs out, the result is
//!   [`NoPathReason::BudgetExhausted`]. The search never runs unbounded.
//!
//! Collisions are checked by [`ObstacleMap::sweep_collides`] over every motion (see
//! [`crate::footprint`]), with never-observed cells traversable unless `unknown_is_obstacle`.
//! The trajectory is resampled evenly (`sample_spacing` to twice that) along the exact arcs.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};
use std::f64::consts::{PI, SQRT_2};
use std::hash::{BuildHasherDefault, Hasher};
use std::time::Instant;

use crate::curves::{advance, dubins, reeds_shepp, wrap_angle, Curve};
use crate::error::{Error, NoPathReason, Result};
use crate::footprint::{Footprint, ObstacleMap, Window};
use crate::grid::OccupancyGrid;
use crate::vehicle::VehicleParams;

/// How far back along the path `plan_along` looks for a local goal with clearance, metres.
const GOAL_SLACK: f64 = 8.0;

/// Parameters of the search, with documented defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HybridOptions {
    /// Heading bins of the closed set (72: 5 degrees).
    pub heading_bins: usize,
    /// Steering angles per direction, odd, from full left to full right (5).
    pub steering_samples: usize,
    /// Arc length of one motion primitive, metres; `None`: 1.5 cells, so that every primitive
    /// leaves the cell it starts in.
    pub primitive_length: Option<f64>,
    /// Whether the vehicle may drive backwards (true).
    pub allow_reverse: bool,
    /// Cost multiplier of backward driving (2.0).
    pub reverse_penalty: f64,
    /// Extra cost per metre driven at full lock, in proportion to the steering angle (0.05).
    pub steer_penalty: f64,
    /// Extra cost per change of steering from full lock to straight (0.1 m).
    pub steer_change_penalty: f64,
    /// Extra cost per change of direction, forward to backward or back (4.0 m).
    pub switch_penalty: f64,
    /// Extra cost per metre driven at zero clearance, falling linearly to 0 at
    /// `obstacle_distance` (0.0: off).
    pub obstacle_weight: f64,
    /// Clearance from the footprint's side beyond which no obstacle cost applies (1.0 m).
    pub obstacle_distance: f64,
    /// Whether never-observed cells are obstacles (false: traversable).
    pub unknown_is_obstacle: bool,
    /// Largest motion of any footprint point between two collision checks, metres (0.05).
    /// Motions passing within half of it of an obstacle are refused.
    pub collision_step: f64,
    /// How far the trajectory's end may be from the goal position, metres; `None`: one cell.
    pub goal_tolerance: Option<f64>,
    /// How far the trajectory's end heading may be from the goal heading, radians (5 degrees).
    pub heading_tolerance: f64,
    /// Most expansions between two tries of the analytic curve to the goal (10); near the
    /// goal it is tried at every expansion.
    pub analytic_interval: usize,
    /// Within this distance of the goal (metres) the heuristic includes the curve length;
    /// `None`: 6 minimum turning radii.
    pub curve_heuristic_radius: Option<f64>,
    /// Multiplier of the heuristic (1.3; 1.0 is plain A*). Above 1 the search expands far
    /// fewer states and may return a costlier trajectory: on the benchmark suite 1.3 costs 4%
    /// more than 1.0 and cuts the 95th-percentile time from 170 ms to 21 ms.
    pub heuristic_weight: f64,
    /// Most expansions per search (200 000).
    pub max_expansions: usize,
    /// Most seconds per search (1.0); 0 for no time limit.
    pub time_limit: f64,
    /// Spacing of the output trajectory's points, metres (0.1): each run in one direction is
    /// split into equal steps of `sample_spacing` to `2 * sample_spacing`.
    pub sample_spacing: f64,
    /// Room around the start and goal that `plan` searches, metres (10.0).
    pub window_margin: f64,
    /// Clearance `plan_along` prefers around the local goal's footprint, metres (0.3), taking
    /// a goal up to 8 m of path nearer than the farthest one the footprint fits at to get it.
    pub goal_clearance: f64,
}

impl Default for HybridOptions {
    fn default() -> Self {
        HybridOptions {
            heading_bins: 72,
            steering_samples: 5,
            primitive_length: None,
            allow_reverse: true,
            reverse_penalty: 2.0,
            steer_penalty: 0.05,
            steer_change_penalty: 0.1,
            switch_penalty: 4.0,
            obstacle_weight: 0.0,
            obstacle_distance: 1.0,
            unknown_is_obstacle: false,
            collision_step: 0.05,
            goal_tolerance: None,
            heading_tolerance: 5f64.to_radians(),
            analytic_interval: 10,
            curve_heuristic_radius: None,
            heuristic_weight: 1.3,
            max_expansions: 200_000,
            time_limit: 1.0,
            sample_spacing: 0.1,
            window_margin: 10.0,
            goal_clearance: 0.3,
        }
    }
}

fn check(ok: bool, arg: &'static str, expected: &str, got: impl ToString) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(Error::invalid(arg, expected, got))
    }
}

fn check_metres(v: f64, arg: &'static str, lo: f64, hi: f64) -> Result<()> {
    check(
        v.is_finite() && v >= lo && v <= hi,
        arg,
        &format!("a number of metres in [{lo}, {hi}]"),
        v,
    )
}

impl HybridOptions {
    /// Checks every field, naming the first one out of range.
    pub fn validate(&self) -> Result<()> {
        let o = self;
        check(
            (4..=3600).contains(&o.heading_bins),
            "heading_bins",
            "an integer from 4 to 3600",
            o.heading_bins,
        )?;
        check(
            o.steering_samples % 2 == 1 && (3..=31).contains(&o.steering_samples),
            "steering_samples",
            "an odd integer from 3 to 31",
            o.steering_samples,
        )?;
        if let Some(l) = o.primitive_length {
            check_metres(l, "primitive_length", 1e-3, 100.0)?;
        }
        check(
            o.reverse_penalty.is_finite() && o.reverse_penalty >= 1.0 && o.reverse_penalty <= 1e6,
            "reverse_penalty",
            "a multiplier in [1, 1e6]",
            o.reverse_penalty,
        )?;
        check_metres(o.steer_penalty, "steer_penalty", 0.0, 1e6)?;
        check_metres(o.steer_change_penalty, "steer_change_penalty", 0.0, 1e6)?;
        check_metres(o.switch_penalty, "switch_penalty", 0.0, 1e6)?;
        check_metres(o.obstacle_weight, "obstacle_weight", 0.0, 1e6)?;
        check_metres(o.obstacle_distance, "obstacle_distance", 1e-3, 1e3)?;
        check_metres(o.collision_step, "collision_step", 1e-3, 1.0)?;
        if let Some(t) = o.goal_tolerance {
            check_metres(t, "goal_tolerance", 0.0, 1e3)?;
        }
        check(
            o.heading_tolerance.is_finite() && (0.0..=PI).contains(&o.heading_tolerance),
            "heading_tolerance",
            "radians in [0, pi]",
            o.heading_tolerance,
        )?;
        check(
            (1..=1_000_000).contains(&o.analytic_interval),
            "analytic_interval",
            "an integer from 1 to 1000000",
            o.analytic_interval,
        )?;
        if let Some(r) = o.curve_heuristic_radius {
            check_metres(r, "curve_heuristic_radius", 0.0, 1e6)?;
        }
        check(
            o.heuristic_weight.is_finite() && (1.0..=100.0).contains(&o.heuristic_weight),
            "heuristic_weight",
            "a multiplier in [1, 100]",
            o.heuristic_weight,
        )?;
        check(
            (1..=100_000_000).contains(&o.max_expansions),
            "max_expansions",
            "an integer from 1 to 100000000",
            o.max_expansions,
        )?;
        check(
            o.time_limit.is_finite() && (0.0..=3600.0).contains(&o.time_limit),
            "time_limit",
            "seconds in [0, 3600] (0: none)",
            o.time_limit,
        )?;
        check_metres(o.sample_spacing, "sample_spacing", 1e-3, 10.0)?;
        check_metres(o.window_margin, "window_margin", 0.0, 1e4)?;
        check_metres(o.goal_clearance, "goal_clearance", 0.0, 1e2)?;
        Ok(())
    }
}

/// Work done by one search.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LocalStats {
    /// States taken from the open set and expanded.
    pub expansions: u64,
    /// States created (successors that passed the collision check).
    pub nodes: u64,
    /// Analytic curves to the goal tried.
    pub analytic_attempts: u64,
    /// Whether the trajectory ends with an analytic curve.
    pub analytic: bool,
    /// Seconds spent on the obstacle map and the Dijkstra heuristic.
    pub setup_seconds: f64,
    /// Seconds spent on the whole call.
    pub seconds: f64,
}

/// A local trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalPlan {
    /// Rows (x, y, heading, direction): the rear axle's pose and the direction (+1 forward,
    /// -1 backward) of the motion from this row to the next.
    pub trajectory: Vec<[f64; 4]>,
    /// The goal pose planned to.
    pub goal: [f64; 3],
    /// Cost of the trajectory (metres, with the penalties).
    pub cost: f64,
    /// Distance driven, metres.
    pub length: f64,
    pub stats: LocalStats,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    pose: [f64; 3],
    g: f64,
    parent: u32,
    /// The motion from the parent: curvature and signed length (0 for the start).
    k: f64,
    len: f64,
    closed: bool,
    /// Replaced in its slot by a cheaper state: skip when popped.
    dead: bool,
}

/// A multiplicative hash for the (cell, heading bin) keys.
#[derive(Default, Clone, Copy)]
struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.write_u64(*b as u64);
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0 ^ v)
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .rotate_left(29);
    }
}

/// The planner: vehicle, options and search memory reused from one query to the next.
#[derive(Debug, Clone)]
pub struct HybridAStar {
    vehicle: VehicleParams,
    footprint: Footprint,
    options: HybridOptions,
    nodes: Vec<Node>,
    open: BinaryHeap<Reverse<(u64, u32)>>,
    slots: HashMap<u64, u32, BuildHasherDefault<KeyHasher>>,
    holonomic: Vec<f32>,
    /// Dijkstra scratch: blocked or finished cells, and the three buckets.
    done: Vec<u8>,
    buckets: [Vec<u32>; 3],
}

/// One query's fixed quantities.
struct Query<'a> {
    map: &'a ObstacleMap,
    goal: [f64; 3],
    step: f64,
    tolerance: f64,
    radius: f64,
    curve_radius: f64,
    /// (curvature, steering fraction) per steering sample.
    steering: Vec<(f64, f64)>,
    started: Instant,
}

impl HybridAStar {
    pub fn new(vehicle: VehicleParams, options: HybridOptions) -> Result<Self> {
        vehicle.validate()?;
        options.validate()?;
        Ok(HybridAStar {
            vehicle,
            footprint: Footprint::new(&vehicle),
            options,
            nodes: Vec::new(),
            open: BinaryHeap::new(),
            slots: HashMap::default(),
            holonomic: Vec::new(),
            done: Vec::new(),
            buckets: Default::default(),
        })
    }

    pub fn vehicle(&self) -> VehicleParams {
        self.vehicle
    }
    pub fn options(&self) -> HybridOptions {
        self.options
    }

    /// Whether the footprint at `pose` meets an obstacle of `grid` (outside the grid counts
    /// as an obstacle), with no margin.
    pub fn collides(&self, grid: &OccupancyGrid, pose: [f64; 3]) -> Result<bool> {
        check_pose(pose, "pose")?;
        let r = self.vehicle.max_reach() + grid.cell_size();
        let window = Window::around(grid, [pose[0] - r, pose[1] - r], [pose[0] + r, pose[1] + r]);
        Ok(match window {
            Some(w) => ObstacleMap::new(grid, w, self.options.unknown_is_obstacle)?.collides(
                &self.vehicle,
                pose,
                0.0,
            ),
            None => true,
        })
    }

    /// Plans from pose `start` to pose `goal` inside the box around both grown by
    /// `window_margin`.
    pub fn plan(
        &mut self,
        grid: &OccupancyGrid,
        start: [f64; 3],
        goal: [f64; 3],
    ) -> Result<LocalPlan> {
        let started = Instant::now();
        check_pose(start, "start")?;
        check_pose(goal, "goal")?;
        inside(grid, start, "start")?;
        inside(grid, goal, "goal")?;
        let m = self.options.window_margin + self.vehicle.max_reach();
        let window = Window::around(
            grid,
            [start[0].min(goal[0]) - m, start[1].min(goal[1]) - m],
            [start[0].max(goal[0]) + m, start[1].max(goal[1]) + m],
        )
        .ok_or_else(|| Error::invalid("start", "a pose inside the grid", fmt_pose(start)))?;
        let map = ObstacleMap::new(grid, window, self.options.unknown_is_obstacle)?;
        self.search(&map, start, goal, started)
    }

    /// Plans from `pose` toward the global `path` (cells (ix, iy), as D* Lite returns them)
    /// inside the `window` x `window` metre square centred on the pose: the local goal is the
    /// farthest path point, walking on from the one nearest the vehicle, still inside the
    /// window whose footprint is free (or up to 8 m of path nearer, one keeping
    /// `goal_clearance`), with the path's heading there (the chord from 1.5 m before it to
    /// 1.5 m after).
    pub fn plan_along(
        &mut self,
        grid: &OccupancyGrid,
        pose: [f64; 3],
        path: &[[i64; 2]],
        window: f64,
    ) -> Result<LocalPlan> {
        let started = Instant::now();
        check_pose(pose, "pose")?;
        inside(grid, pose, "pose")?;
        check(
            window.is_finite() && window > 0.0 && window <= 1e5,
            "window",
            "a side in metres in (0, 1e5]",
            window,
        )?;
        if path.is_empty() {
            return Err(Error::invalid("path", "at least one cell (ix, iy)", "none"));
        }
        let h = 0.5 * window;
        let win = Window::around(grid, [pose[0] - h, pose[1] - h], [pose[0] + h, pose[1] + h])
            .ok_or_else(|| Error::invalid("pose", "a pose inside the grid", fmt_pose(pose)))?;
        let map = ObstacleMap::new(grid, win, self.options.unknown_is_obstacle)?;
        let goal = self.local_goal(grid, &map, pose, path)?;
        self.search(&map, pose, goal, started)
    }

    /// The local goal for [`plan_along`](Self::plan_along): the farthest path point, walking
    /// on from the one nearest the vehicle while inside the window, whose footprint is free,
    /// or up to `GOAL_SLACK` of path nearer one that keeps `goal_clearance`; with the path's
    /// heading there.
    fn local_goal(
        &self,
        grid: &OccupancyGrid,
        map: &ObstacleMap,
        pose: [f64; 3],
        path: &[[i64; 2]],
    ) -> Result<[f64; 3]> {
        let centre = |c: [i64; 2]| {
            let p = grid.cell_to_world(c[0], c[1]);
            [p.x, p.y]
        };
        let nearest = path
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let p = centre(*c);
                (i, (p[0] - pose[0]).hypot(p[1] - pose[1]))
            })
            .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a })
            .0;
        let win = map.window();
        let mut last = nearest;
        while last + 1 < path.len() && win.contains(path[last + 1][0], path[last + 1][1]) {
            last += 1;
        }
        // The path's heading at point i: the chord over 1.5 m either side, which smooths the
        // 45-degree steps of an 8-connected path.
        let span = ((1.5 / grid.cell_size()).round() as usize).max(1);
        let heading_at = |i: usize| {
            let (a, b) = (i.saturating_sub(span), (i + span).min(path.len() - 1));
            let (pa, pb) = (centre(path[a]), centre(path[b]));
            if a == b {
                pose[2]
            } else {
                (pb[1] - pa[1]).atan2(pb[0] - pa[0])
            }
        };
        let tight = 0.5 * self.options.collision_step;
        let goal_at = |i: usize| {
            let p = centre(path[i]);
            [p[0], p[1], heading_at(i)]
        };
        // The farthest point the footprint fits at all; then, within `GOAL_SLACK` metres of
        // path before it, the farthest that also keeps `goal_clearance` (a goal wedged
        // against an obstacle or the window's edge is slow or impossible to reach with the
        // right heading).
        let fits = (nearest..=last)
            .rev()
            .find(|&i| !map.collides(&self.vehicle, goal_at(i), tight));
        if let Some(far) = fits {
            let clear = self.options.goal_clearance.max(tight);
            let mut back = 0.0;
            for i in (nearest..=far).rev() {
                if i < far {
                    let (a, b) = (centre(path[i]), centre(path[i + 1]));
                    back += (b[0] - a[0]).hypot(b[1] - a[1]);
                }
                if back > GOAL_SLACK {
                    break;
                }
                if !map.collides(&self.vehicle, goal_at(i), clear) {
                    return Ok(goal_at(i));
                }
            }
            return Ok(goal_at(far));
        }
        let p = centre(path[last]);
        Err(Error::NoPath {
            start: cell_of(grid, pose),
            goal: cell_of(grid, [p[0], p[1], 0.0]),
            reason: NoPathReason::GoalInCollision,
        })
    }

    fn search(
        &mut self,
        map: &ObstacleMap,
        start: [f64; 3],
        goal: [f64; 3],
        started: Instant,
    ) -> Result<LocalPlan> {
        let o = self.options;
        let v = self.vehicle;
        let s = map.cell_size();
        let step = o.collision_step;
        let start_cell = map.cell_of(start);
        let goal_cell = map.cell_of(goal);
        let fail = |reason| Error::NoPath {
            start: start_cell,
            goal: goal_cell,
            reason,
        };
        if map.collides(&v, start, 0.5 * step) {
            return Err(fail(NoPathReason::StartInCollision));
        }
        if map.collides(&v, goal, 0.5 * step) {
            return Err(fail(NoPathReason::GoalInCollision));
        }
        let radius = v.min_turning_radius();
        let kmax = v.max_curvature();
        let n = o.steering_samples;
        let steering: Vec<(f64, f64)> = (0..n)
            .map(|i| {
                let frac = 2.0 * i as f64 / (n - 1) as f64 - 1.0;
                (v.curvature(frac * v.max_steer).clamp(-kmax, kmax), frac)
            })
            .collect();
        let q = Query {
            map,
            goal,
            step,
            tolerance: o.goal_tolerance.unwrap_or(s),
            radius,
            curve_radius: o.curve_heuristic_radius.unwrap_or(6.0 * radius),
            steering,
            started,
        };
        self.dijkstra_from(map, goal);
        let setup_seconds = started.elapsed().as_secs_f64();
        let mut stats = LocalStats {
            setup_seconds,
            ..LocalStats::default()
        };
        if self.reached(&q, start) {
            return Ok(self.finish(&q, &[], start, 0.0, stats));
        }
        let h0 = self.heuristic(&q, start);
        if !h0.is_finite() {
            return Err(fail(NoPathReason::Unreachable));
        }
        self.nodes.clear();
        self.open.clear();
        self.slots.clear();
        self.nodes.push(Node {
            pose: start,
            g: 0.0,
            parent: u32::MAX,
            k: 0.0,
            len: 0.0,
            closed: false,
            dead: false,
        });
        if let Some(key) = self.key(map, start) {
            self.slots.insert(key, 0);
        }
        self.open.push(Reverse((h0.to_bits(), 0)));
        let primitive = o.primitive_length.unwrap_or(1.5 * s);
        let mut since_analytic = usize::MAX / 2;
        while let Some(Reverse((_, idx))) = self.open.pop() {
            let node = self.nodes[idx as usize];
            if node.closed || node.dead {
                continue;
            }
            self.nodes[idx as usize].closed = true;
            stats.expansions += 1;
            if stats.expansions as usize > o.max_expansions
                || (o.time_limit > 0.0
                    && stats.expansions.is_multiple_of(64)
                    && started.elapsed().as_secs_f64() > o.time_limit)
            {
                return Err(fail(NoPathReason::BudgetExhausted));
            }
            if self.reached(&q, node.pose) {
                let plan = self.finish(&q, &self.chain(idx), start, node.g, stats);
                return Ok(plan);
            }
            let dist = ((goal[0] - node.pose[0]).powi(2) + (goal[1] - node.pose[1]).powi(2)).sqrt();
            let interval = ((dist / (2.0 * radius)) as usize).clamp(1, o.analytic_interval);
            since_analytic += 1;
            if since_analytic >= interval {
                since_analytic = 0;
                stats.analytic_attempts += 1;
                if let Some(curve) = self.analytic(&q, node.pose) {
                    let mut pieces = self.chain(idx);
                    let (mut g, mut at) = (node.g, node.pose);
                    let mut prev = pieces.last().copied();
                    for (k, len) in curve.pieces() {
                        g += self.motion_cost(&q, k, len, prev, at);
                        at = advance(at, k, len);
                        prev = Some((k, len));
                    }
                    pieces.extend(curve.pieces());
                    stats.analytic = true;
                    return Ok(self.finish(&q, &pieces, start, g, stats));
                }
            }
            let prev = (node.parent != u32::MAX).then_some((node.k, node.len));
            let dirs: &[f64] = if o.allow_reverse {
                &[1.0, -1.0]
            } else {
                &[1.0]
            };
            for &dir in dirs {
                for si in 0..q.steering.len() {
                    let k = q.steering[si].0;
                    let len = dir * primitive;
                    let pose = advance(node.pose, k, len);
                    let Some(key) = self.key(map, pose) else {
                        continue;
                    };
                    let g = node.g + self.motion_cost(&q, k, len, prev, node.pose);
                    let old = self.slots.get(&key).copied();
                    if let Some(old) = old {
                        let other = &self.nodes[old as usize];
                        if other.closed || other.g <= g {
                            continue;
                        }
                    }
                    if map.sweep(&self.footprint, node.pose, k, len, step) {
                        continue;
                    }
                    let h = self.heuristic(&q, pose);
                    if !h.is_finite() {
                        continue;
                    }
                    if let Some(old) = old {
                        self.nodes[old as usize].dead = true;
                    }
                    let id = self.nodes.len() as u32;
                    self.nodes.push(Node {
                        pose,
                        g,
                        parent: idx,
                        k,
                        len,
                        closed: false,
                        dead: false,
                    });
                    stats.nodes += 1;
                    self.slots.insert(key, id);
                    self.open
                        .push(Reverse(((g + o.heuristic_weight * h).to_bits(), id)));
                }
            }
        }
        Err(fail(NoPathReason::Unreachable))
    }

    /// The closed-set key of `pose`: its padded cell and heading bin.
    fn key(&self, map: &ObstacleMap, pose: [f64; 3]) -> Option<u64> {
        let cell = map.padded_index_at(pose[0], pose[1])? as u64;
        let bins = self.options.heading_bins;
        let turn = pose[2].rem_euclid(2.0 * PI) / (2.0 * PI);
        let bin = ((turn * bins as f64) as usize).min(bins - 1) as u64;
        Some(cell * bins as u64 + bin)
    }

    fn reached(&self, q: &Query<'_>, pose: [f64; 3]) -> bool {
        let (dx, dy) = (pose[0] - q.goal[0], pose[1] - q.goal[1]);
        (dx * dx + dy * dy).sqrt() <= q.tolerance
            && wrap_angle(pose[2] - q.goal[2]).abs() <= self.options.heading_tolerance
    }

    /// Cost of driving `len` metres at curvature `k` after the motion `prev`, from `from`.
    fn motion_cost(
        &self,
        q: &Query<'_>,
        k: f64,
        len: f64,
        prev: Option<(f64, f64)>,
        from: [f64; 3],
    ) -> f64 {
        let o = &self.options;
        let v = &self.vehicle;
        let d = len.abs();
        let frac = (k * v.wheelbase).atan().abs() / v.max_steer;
        let mut c = if len < 0.0 { d * o.reverse_penalty } else { d };
        c += o.steer_penalty * frac.min(1.0) * d;
        if let Some((pk, plen)) = prev {
            let pfrac = (pk * v.wheelbase).atan() / v.max_steer;
            let sfrac = (k * v.wheelbase).atan() / v.max_steer;
            c += o.steer_change_penalty * (sfrac - pfrac).abs();
            if (plen < 0.0) != (len < 0.0) {
                c += o.switch_penalty;
            }
        }
        if o.obstacle_weight > 0.0 {
            let to = advance(from, k, len);
            let off = v.center_offset();
            let (sn, cs) = to[2].sin_cos();
            let clear = q.map.clearance(to[0] + off * cs, to[1] + off * sn) - 0.5 * v.width;
            let near = (1.0 - clear.max(0.0) / o.obstacle_distance).max(0.0);
            c += o.obstacle_weight * near * d;
        }
        c
    }

    /// The footprint centre of `pose`.
    fn centre(&self, pose: [f64; 3]) -> [f64; 2] {
        let c = self.vehicle.center_offset();
        let (sn, cs) = pose[2].sin_cos();
        [pose[0] + c * cs, pose[1] + c * sn]
    }

    /// The obstacle-aware distance: the Dijkstra distance of the footprint centre.
    fn holonomic_at(&self, q: &Query<'_>, pose: [f64; 3]) -> f64 {
        let c = self.centre(pose);
        match q.map.padded_index_at(c[0], c[1]) {
            Some(i) => self.holonomic[i] as f64,
            None => f64::INFINITY,
        }
    }

    fn heuristic(&self, q: &Query<'_>, pose: [f64; 3]) -> f64 {
        let hol = self.holonomic_at(q, pose);
        if !hol.is_finite() {
            return f64::INFINITY;
        }
        let (dx, dy) = (q.goal[0] - pose[0], q.goal[1] - pose[1]);
        if dx * dx + dy * dy > q.curve_radius * q.curve_radius {
            return hol;
        }
        let curve = if self.options.allow_reverse {
            reeds_shepp(pose, q.goal, q.radius)
        } else {
            dubins(pose, q.goal, q.radius)
        };
        hol.max(curve.map_or(0.0, |c| c.length()))
    }

    /// The obstacle-free curve from `pose` to the goal, if there is one.
    fn analytic(&self, q: &Query<'_>, pose: [f64; 3]) -> Option<Curve> {
        let curve = if self.options.allow_reverse {
            reeds_shepp(pose, q.goal, q.radius)
        } else {
            dubins(pose, q.goal, q.radius)
        }?;
        // A curve much shorter than the obstacle-aware distance must cross an obstacle: the
        // grid distance exceeds a free path's length by at most the octile factor (1.0824)
        // plus a cell diagonal at each end, and the centre drives at most 4% farther than
        // the axle at full lock.
        let hol = self.holonomic_at(q, pose);
        let stretch = (1.0 + (self.vehicle.center_offset() / q.radius).powi(2)).sqrt();
        if curve.length() * stretch * 1.0824 + 2.0 * SQRT_2 * q.map.cell_size() < hol {
            return None;
        }
        let mut at = pose;
        for (k, len) in curve.pieces() {
            if q.map.sweep(&self.footprint, at, k, len, q.step) {
                return None;
            }
            at = advance(at, k, len);
        }
        Some(curve)
    }

    /// The motions from the start to node `idx`.
    fn chain(&self, mut idx: u32) -> Vec<(f64, f64)> {
        let mut out = Vec::new();
        while idx != u32::MAX {
            let n = &self.nodes[idx as usize];
            if n.parent != u32::MAX {
                out.push((n.k, n.len));
            }
            idx = n.parent;
        }
        out.reverse();
        out
    }

    fn finish(
        &self,
        q: &Query<'_>,
        pieces: &[(f64, f64)],
        start: [f64; 3],
        cost: f64,
        mut stats: LocalStats,
    ) -> LocalPlan {
        let trajectory = resample(start, pieces, self.options.sample_spacing);
        stats.seconds = q.started.elapsed().as_secs_f64();
        LocalPlan {
            trajectory,
            goal: q.goal,
            cost,
            length: pieces.iter().map(|p| p.1.abs()).sum(),
            stats,
        }
    }

    /// 8-connected Dijkstra distances (metres) from the goal's footprint centre over the
    /// padded window, into `self.holonomic`. A cell is blocked when every point in it is
    /// closer than half the vehicle's width to a blocked cell, so that no free pose has its
    /// footprint centre there: gaps the vehicle cannot fit through sideways are closed.
    fn dijkstra_from(&mut self, map: &ObstacleMap, goal: [f64; 3]) {
        let (pw, ph) = map.padded_size();
        let s = map.cell_size();
        let inscribed = 0.5 * self.vehicle.width.min(self.vehicle.length);
        let reach = inscribed - 0.5 * SQRT_2 * s;
        self.holonomic.clear();
        self.holonomic.resize(pw * ph, f32::INFINITY);
        let c = self.centre(goal);
        let Some(g) = map.padded_index_at(c[0], c[1]) else {
            return;
        };
        if g % pw == 0 || g / pw == 0 || g % pw == pw - 1 || g / pw == ph - 1 {
            return;
        }
        // Dial's algorithm in cell units: moves cost 1 or sqrt(2), so with buckets one unit
        // wide a state can only improve states in later buckets, and each bucket is final
        // when reached, in any order. Three buckets in rotation suffice (1 + sqrt 2 < 3).
        let limit = reach.max(0.0) + 1e-9;
        let pw_i = pw as isize;
        self.done.clear();
        self.done.resize(pw * ph, 0);
        for (i, d) in self.done.iter_mut().enumerate() {
            let (x, y) = (i % pw, i / pw);
            // The ring around the window is blocked; so are cells too close to obstacles.
            if x == 0 || y == 0 || x == pw - 1 || y == ph - 1 || map.padded_distance(i) <= limit {
                *d = 1;
            }
        }
        let offsets: [(isize, f32); 8] = [
            (1, 1.0),
            (-1, 1.0),
            (pw_i, 1.0),
            (-pw_i, 1.0),
            (pw_i + 1, SQRT_2 as f32),
            (pw_i - 1, SQRT_2 as f32),
            (1 - pw_i, SQRT_2 as f32),
            (-1 - pw_i, SQRT_2 as f32),
        ];
        let mut buckets = std::mem::take(&mut self.buckets);
        for b in &mut buckets {
            b.clear();
        }
        let mut hol = std::mem::take(&mut self.holonomic);
        hol[g] = 0.0;
        self.done[g] = 0;
        buckets[0].push(g as u32);
        let mut k = 0usize;
        let mut pending = 1usize;
        while pending > 0 {
            let mut bucket = std::mem::take(&mut buckets[k % 3]);
            pending -= bucket.len();
            for &i in &bucket {
                let i = i as usize;
                if self.done[i] != 0 || hol[i] as usize != k {
                    continue;
                }
                self.done[i] = 1;
                let d = hol[i];
                for (off, w) in offsets {
                    // Cells expanded are never on the ring, so every neighbour is inside.
                    let j = (i as isize + off) as usize;
                    let nd = d + w;
                    if self.done[j] == 0 && nd < hol[j] {
                        hol[j] = nd;
                        buckets[nd as usize % 3].push(j as u32);
                        pending += 1;
                    }
                }
            }
            bucket.clear();
            buckets[k % 3] = bucket;
            k += 1;
        }
        let scale = s as f32;
        for h in &mut hol {
            *h *= scale;
        }
        self.holonomic = hol;
        self.buckets = buckets;
    }
}

/// The motions `pieces` (curvature, signed length) driven from `start`, as rows (x, y,
/// heading, direction): each run in one direction split into `n` equal steps of
/// `spacing` to `2 * spacing` (one shorter step for a run shorter than `spacing`), every point
/// on the exact arcs. A cusp appears once, with the direction of the run it starts.
pub fn resample(start: [f64; 3], pieces: &[(f64, f64)], spacing: f64) -> Vec<[f64; 4]> {
    let mut out = Vec::new();
    let mut pose = start;
    let mut i = 0;
    while i < pieces.len() {
        let dir = if pieces[i].1 < 0.0 { -1.0 } else { 1.0 };
        let mut j = i;
        while j < pieces.len() && (pieces[j].1 < 0.0) == (dir < 0.0) {
            j += 1;
        }
        let run = &pieces[i..j];
        let total: f64 = run.iter().map(|p| p.1.abs()).sum();
        let n = ((total / spacing + 1e-9).floor() as usize).max(1);
        let ds = total / n as f64;
        out.push([pose[0], pose[1], pose[2], dir]);
        let (mut at, mut at_s, mut p) = (pose, 0.0, 0);
        for m in 1..n {
            let target = m as f64 * ds;
            while p + 1 < run.len() && at_s + run[p].1.abs() < target {
                at = advance(at, run[p].0, run[p].1);
                at_s += run[p].1.abs();
                p += 1;
            }
            let q = advance(at, run[p].0, dir * (target - at_s));
            out.push([q[0], q[1], q[2], dir]);
        }
        pose = run.iter().fold(pose, |q, (k, l)| advance(q, *k, *l));
        i = j;
    }
    let dir = match pieces.last() {
        Some(p) if p.1 < 0.0 => -1.0,
        _ => 1.0,
    };
    out.push([pose[0], pose[1], pose[2], dir]);
    out
}

fn check_pose(p: [f64; 3], arg: &'static str) -> Result<()> {
    check(
        p.iter().all(|v| v.is_finite()),
        arg,
        "a finite pose (x, y, heading) in metres and radians",
        fmt_pose(p),
    )
}

fn inside(grid: &OccupancyGrid, p: [f64; 3], arg: &'static str) -> Result<()> {
    let inside = grid
        .world_to_cell(p[0], p[1])
        .and_then(|c| grid.index(c[0], c[1]))
        .is_some();
    check(
        inside,
        arg,
        "a pose whose position is inside the grid",
        fmt_pose(p),
    )
}

fn fmt_pose(p: [f64; 3]) -> String {
    format!("({}, {}, {})", p[0], p[1], p[2])
}

fn cell_of(grid: &OccupancyGrid, p: [f64; 3]) -> [i64; 2] {
    grid.world_to_cell(p[0], p[1])
        .unwrap_or([i64::MIN, i64::MIN])
}

#[cfg(test)]
mod tests;
