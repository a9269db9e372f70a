//! Analytic expansion: from a state being expanded, the obstacle-free Reeds-Shepp curve (or,
//! forward only, Dubins curve) straight to the goal, accepted when its swept footprint is free;
//! tried every few expansions, and at every one near the goal.

use std::f64::consts::SQRT_2;

use super::search::Query;
use super::HybridAStar;
use crate::curves::{advance, Curve};

impl HybridAStar {
    /// Most expansions until the next analytic try from `pose`: one per two turning radii of
    /// distance to the goal, from 1 up to `analytic_interval`.
    pub(super) fn analytic_interval(&self, q: &Query<'_>, pose: [f64; 3]) -> usize {
        let goal = q.goal;
        let dist = ((goal[0] - pose[0]).powi(2) + (goal[1] - pose[1]).powi(2)).sqrt();
        ((dist / (2.0 * q.radius)) as usize).clamp(1, self.options.analytic_interval)
    }

    /// The motions from the start through node `idx` (at `pose`, of cost `g`) and on along a
    /// collision-free curve to the goal, with their cost; `None` if there is no such curve.
    pub(super) fn analytic_expansion(
        &self,
        q: &Query<'_>,
        idx: u32,
        pose: [f64; 3],
        g: f64,
    ) -> Option<(Vec<(f64, f64)>, f64)> {
        let curve = self.free_curve_to_goal(q, pose)?;
        let mut pieces = self.chain(idx);
        let (mut g, mut at) = (g, pose);
        let mut prev = pieces.last().copied();
        for (k, len) in curve.pieces() {
            g += self.motion_cost(q, k, len, prev, at);
            at = advance(at, k, len);
            prev = Some((k, len));
        }
        pieces.extend(curve.pieces());
        Some((pieces, g))
    }

    /// The obstacle-free curve from `pose` to the goal, if there is one.
    fn free_curve_to_goal(&self, q: &Query<'_>, pose: [f64; 3]) -> Option<Curve> {
        let curve = self.curve_to_goal(q, pose)?;
        // A curve much shorter than the obstacle-aware distance must cross an obstacle: the
        // grid distance exceeds a free path's length by at most the octile factor (1.0824)
        // plus a cell diagonal at each end, and the centre drives at most 4% farther than
        // the axle at full lock.
        let obstacle_distance = self.obstacle_heuristic_at(q, pose);
        let stretch = (1.0 + (self.vehicle.center_offset() / q.radius).powi(2)).sqrt();
        if curve.length() * stretch * 1.0824 + 2.0 * SQRT_2 * q.map.cell_size() < obstacle_distance
        {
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
}
