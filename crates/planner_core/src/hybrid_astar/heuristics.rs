//! The search's heuristic: the larger of two lower bounds on the cost to the goal.
//!
//! - The obstacle heuristic: the 8-connected Dijkstra distance from the goal over the window,
//!   computed once per query. It is the distance of the footprint's centre, with the cells
//!   blocked where no free pose can have its centre (closer than half the width to an
//!   obstacle), so gaps too narrow for the vehicle are closed. Dial's bucket queue computes it
//!   exactly in linear time.
//! - The curve heuristic: the length of the Reeds-Shepp (forward only, Dubins) curve to the
//!   goal, which ignores obstacles but respects the turning radius; computed only within
//!   `curve_heuristic_radius` of the goal, since farther out the obstacle heuristic (at least
//!   the straight-line distance) dominates it.

use std::f64::consts::SQRT_2;

use super::search::Query;
use super::HybridAStar;
use crate::curves::{dubins, reeds_shepp, Curve};
use crate::footprint::ObstacleMap;

impl HybridAStar {
    /// The heuristic of `pose`: infinite where the goal cannot be reached from it.
    pub(super) fn heuristic(&self, q: &Query<'_>, pose: [f64; 3]) -> f64 {
        let obstacle = self.obstacle_heuristic_at(q, pose);
        if !obstacle.is_finite() {
            return f64::INFINITY;
        }
        let (dx, dy) = (q.goal[0] - pose[0], q.goal[1] - pose[1]);
        if dx * dx + dy * dy > q.curve_radius * q.curve_radius {
            return obstacle;
        }
        let curve = self.curve_to_goal(q, pose);
        obstacle.max(curve.map_or(0.0, |c| c.length()))
    }

    /// The shortest curve from `pose` to the goal at the minimum turning radius, ignoring
    /// obstacles: Reeds-Shepp when reversing is allowed, Dubins otherwise.
    pub(super) fn curve_to_goal(&self, q: &Query<'_>, pose: [f64; 3]) -> Option<Curve> {
        if self.options.allow_reverse {
            reeds_shepp(pose, q.goal, q.radius)
        } else {
            dubins(pose, q.goal, q.radius)
        }
    }

    /// The footprint centre of `pose`.
    fn centre(&self, pose: [f64; 3]) -> [f64; 2] {
        let c = self.vehicle.center_offset();
        let (sn, cs) = pose[2].sin_cos();
        [pose[0] + c * cs, pose[1] + c * sn]
    }

    /// The obstacle heuristic: the Dijkstra distance of the footprint centre of `pose`.
    pub(super) fn obstacle_heuristic_at(&self, q: &Query<'_>, pose: [f64; 3]) -> f64 {
        let c = self.centre(pose);
        match q.map.padded_index_at(c[0], c[1]) {
            Some(i) => self.obstacle_heuristic[i] as f64,
            None => f64::INFINITY,
        }
    }

    /// 8-connected Dijkstra distances (metres) from the goal's footprint centre over the
    /// padded window, into `self.obstacle_heuristic`. A cell is blocked when every point in it
    /// is closer than half the vehicle's width to a blocked cell, so that no free pose has its
    /// footprint centre there: gaps the vehicle cannot fit through sideways are closed.
    pub(super) fn fill_obstacle_heuristic(&mut self, map: &ObstacleMap, goal: [f64; 3]) {
        let (pw, ph) = map.padded_size();
        let s = map.cell_size();
        let inscribed = 0.5 * self.vehicle.width.min(self.vehicle.length);
        let reach = inscribed - 0.5 * SQRT_2 * s;
        self.obstacle_heuristic.clear();
        self.obstacle_heuristic.resize(pw * ph, f32::INFINITY);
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
        let mut dist = std::mem::take(&mut self.obstacle_heuristic);
        dist[g] = 0.0;
        self.done[g] = 0;
        buckets[0].push(g as u32);
        let mut k = 0usize;
        let mut pending = 1usize;
        while pending > 0 {
            let mut bucket = std::mem::take(&mut buckets[k % 3]);
            pending -= bucket.len();
            for &i in &bucket {
                let i = i as usize;
                if self.done[i] != 0 || dist[i] as usize != k {
                    continue;
                }
                self.done[i] = 1;
                let d = dist[i];
                for (off, w) in offsets {
                    // Cells expanded are never on the ring, so every neighbour is inside.
                    let j = (i as isize + off) as usize;
                    let nd = d + w;
                    if self.done[j] == 0 && nd < dist[j] {
                        dist[j] = nd;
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
        for h in &mut dist {
            *h *= scale;
        }
        self.obstacle_heuristic = dist;
        self.buckets = buckets;
    }
}
