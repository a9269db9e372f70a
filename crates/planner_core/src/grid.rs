//! The occupancy grid: cell values, per-cell height evidence, the rule that fuses a new
//! observation into a cell, and conversions between metres and cells.

use nalgebra::{Point2, Vector2};

use crate::error::{Error, Result};

/// A cell that the last fused evidence says can be driven on.
pub const FREE: u8 = 0;
/// A cell that holds something the vehicle must not enter.
pub const OCCUPIED: u8 = 1;
/// A cell never observed (the state every cell starts in).
pub const UNKNOWN: u8 = 255;

/// Largest width or height accepted, in cells.
pub const MAX_SIDE: usize = 1 << 16;
/// Largest number of cells accepted (about 1.2 GB of grid with its height evidence).
pub const MAX_CELLS: usize = 1 << 26;

/// Smallest and largest cell size accepted, in metres: beyond these the grid's arithmetic
/// (f32 reciprocals in the voxeliser) would lose the exact cell rule.
pub const MIN_CELL_SIZE: f64 = 1e-9;
pub const MAX_CELL_SIZE: f64 = 1e9;

// Log-odds clamping bounds, as in OctoMap: probabilities 0.12 and 0.97, i.e. ln(0.12 / 0.88) and
// ln(0.97 / 0.03) rounded to f32 (the `#[test]` below checks the digits).
const LOG_ODDS_MIN: f32 = -1.992_430_2;
const LOG_ODDS_MAX: f32 = 3.476_098_8;

/// How a new observation of a cell is fused with what the cell held before.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UpdateRule {
    /// The latest frame wins: a cell seen in this frame is occupied when it received at least
    /// one not-drivable point, free otherwise. Cells not seen keep their value.
    Latest,
    /// Evidence accumulates (OctoMap-style): each frame that sees a cell adds the log-odds of a
    /// hit (some not-drivable point) or of a miss (only drivable points), clamped to
    /// [ln(0.12/0.88), ln(0.97/0.03)]; the cell is occupied while its log-odds is above zero.
    LogOdds {
        /// log(p_hit / (1 - p_hit)), positive.
        hit: f32,
        /// log(p_miss / (1 - p_miss)), negative.
        miss: f32,
    },
}

impl UpdateRule {
    /// The log-odds rule from the probability that a frame seeing an obstacle in a cell is right
    /// (`p_hit`, in (0.5, 1)) and from the probability of occupancy after a frame that saw only
    /// drivable points (`p_miss`, in (0, 0.5)).
    pub fn log_odds(p_hit: f64, p_miss: f64) -> Result<Self> {
        if !(p_hit > 0.5 && p_hit < 1.0) {
            return Err(Error::invalid("p_hit", "a probability in (0.5, 1)", p_hit));
        }
        if !(p_miss > 0.0 && p_miss < 0.5) {
            return Err(Error::invalid(
                "p_miss",
                "a probability in (0, 0.5)",
                p_miss,
            ));
        }
        Ok(UpdateRule::LogOdds {
            hit: (p_hit / (1.0 - p_hit)).ln() as f32,
            miss: (p_miss / (1.0 - p_miss)).ln() as f32,
        })
    }

    /// A cell's new value after a frame that saw it, and saw an obstacle in it or not;
    /// `log_odds` is the cell's, updated under [`UpdateRule::LogOdds`].
    pub(crate) fn fuse(self, log_odds: &mut f32, saw_obstacle: bool) -> u8 {
        match self {
            UpdateRule::Latest => {
                if saw_obstacle {
                    OCCUPIED
                } else {
                    FREE
                }
            }
            UpdateRule::LogOdds { hit, miss } => {
                let l = log_odds;
                *l = (*l + if saw_obstacle { hit } else { miss }).clamp(LOG_ODDS_MIN, LOG_ODDS_MAX);
                if *l > 0.0 {
                    OCCUPIED
                } else {
                    FREE
                }
            }
        }
    }
}

/// What the points told a cell about height, accumulated over every frame, and the cell's
/// log-odds of occupancy (used by [`UpdateRule::LogOdds`] only). 16 bytes: one cache access.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(16))]
pub(crate) struct CellEvidence {
    /// The lowest z, negated, so that both bounds grow by `max` (one SIMD operation).
    pub neg_z_min: f32,
    pub z_max: f32,
    pub count: u32,
    pub log_odds: f32,
}

impl CellEvidence {
    const EMPTY: CellEvidence = CellEvidence {
        neg_z_min: f32::NEG_INFINITY,
        z_max: f32::NEG_INFINITY,
        count: 0,
        log_odds: 0.0,
    };
}

/// Cells per byte of [`OccupancyGrid::frame_flags`]: cell `i`'s flags are [`SEEN`] and
/// [`SAW_OBSTACLE`] shifted by `i % FRAME_CELLS`, in byte `i / FRAME_CELLS`.
pub(crate) const FRAME_CELLS: usize = 4;
/// The cell was seen in this frame.
pub(crate) const SEEN: u8 = 1;
/// The cell saw an obstacle in this frame.
pub(crate) const SAW_OBSTACLE: u8 = 1 << FRAME_CELLS;

/// A width x height grid of cells `cell_size` metres wide whose cell (0, 0) has its lower-left
/// corner at `origin`.
#[derive(Clone)]
pub struct OccupancyGrid {
    width: usize,
    height: usize,
    cell_size: f64,
    origin: Point2<f64>,
    rule: UpdateRule,
    pub(crate) values: Vec<u8>,
    /// One entry per cell, plus a sentinel at index `width * height` that absorbs the writes of
    /// dropped points, so that voxelisation needs no branch per point.
    pub(crate) evidence: Vec<CellEvidence>,
    /// Voxelisation scratch, zero between calls: the frame's flags, [`FRAME_CELLS`] cells a byte
    /// (the sentinel included, padded to whole u64 words). Small enough to stay near the L1
    /// cache when points scatter, and neighbouring cells share a byte only four at a time, so
    /// that updates of nearby cells seldom wait on one another; the end of a frame skips 32
    /// unseen cells at a time.
    pub(crate) frame_flags: Vec<u8>,
    /// Voxelisation scratch reused across calls (not cloned).
    pub(crate) scratch: crate::voxelize::Scratch,
}

impl std::fmt::Debug for OccupancyGrid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OccupancyGrid")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("cell_size", &self.cell_size)
            .field("origin", &(self.origin.x, self.origin.y))
            .field("rule", &self.rule)
            .finish_non_exhaustive()
    }
}

fn check_geometry(width: usize, height: usize, cell_size: f64, origin: [f64; 2]) -> Result<()> {
    if width == 0 || width > MAX_SIDE {
        return Err(Error::invalid(
            "width",
            format!("1 to {MAX_SIDE} cells"),
            width,
        ));
    }
    if height == 0 || height > MAX_SIDE {
        return Err(Error::invalid(
            "height",
            format!("1 to {MAX_SIDE} cells"),
            height,
        ));
    }
    if width * height > MAX_CELLS {
        return Err(Error::invalid(
            "width * height",
            format!("at most {MAX_CELLS} cells"),
            width * height,
        ));
    }
    if !(MIN_CELL_SIZE..=MAX_CELL_SIZE).contains(&cell_size) {
        return Err(Error::invalid(
            "cell_size",
            format!("a finite number of metres from {MIN_CELL_SIZE:e} to {MAX_CELL_SIZE:e}"),
            cell_size,
        ));
    }
    if !(origin[0].is_finite() && origin[1].is_finite()) {
        return Err(Error::invalid(
            "origin",
            "finite (x, y) in metres",
            format!("({}, {})", origin[0], origin[1]),
        ));
    }
    Ok(())
}

impl OccupancyGrid {
    /// A grid with every cell [`UNKNOWN`].
    pub fn new(
        width: usize,
        height: usize,
        cell_size: f64,
        origin: [f64; 2],
        rule: UpdateRule,
    ) -> Result<Self> {
        check_geometry(width, height, cell_size, origin)?;
        let n = width * height;
        Ok(OccupancyGrid {
            width,
            height,
            cell_size,
            origin: Point2::new(origin[0], origin[1]),
            rule,
            values: filled(n, UNKNOWN)?,
            evidence: filled(n + 1, CellEvidence::EMPTY)?,
            frame_flags: filled((n + 1).div_ceil(FRAME_CELLS).next_multiple_of(8), 0)?,
            scratch: Default::default(),
        })
    }

    /// A grid holding `values` (row-major, `height` rows of `width`), each one of
    /// [`FREE`], [`OCCUPIED`], [`UNKNOWN`]. No height evidence.
    pub fn from_values(
        values: &[u8],
        width: usize,
        height: usize,
        cell_size: f64,
        origin: [f64; 2],
        rule: UpdateRule,
    ) -> Result<Self> {
        let mut grid = Self::new(width, height, cell_size, origin, rule)?;
        if values.len() != width * height {
            return Err(Error::invalid(
                "cells",
                format!("{} values ({height} x {width})", width * height),
                values.len(),
            ));
        }
        if let Some(bad) = values.iter().find(|v| !is_cell_value(**v)) {
            return Err(Error::invalid(
                "cells",
                format!("values {FREE} (free), {OCCUPIED} (occupied) or {UNKNOWN} (unknown)"),
                bad,
            ));
        }
        grid.values.copy_from_slice(values);
        for (i, v) in values.iter().enumerate() {
            grid.seed_log_odds(i, *v);
        }
        Ok(grid)
    }

    pub fn width(&self) -> usize {
        self.width
    }
    pub fn height(&self) -> usize {
        self.height
    }
    pub fn cell_size(&self) -> f64 {
        self.cell_size
    }
    pub fn origin(&self) -> Point2<f64> {
        self.origin
    }
    pub fn rule(&self) -> UpdateRule {
        self.rule
    }
    /// Row-major cell values.
    pub fn values(&self) -> &[u8] {
        &self.values
    }

    /// Flat index of cell (ix, iy), or `None` outside the grid.
    pub fn index(&self, ix: i64, iy: i64) -> Option<usize> {
        cell_index(ix, iy, self.width, self.height)
    }

    /// Value of cell (ix, iy), or `None` outside the grid.
    pub fn get(&self, ix: i64, iy: i64) -> Option<u8> {
        self.index(ix, iy).map(|i| self.values[i])
    }

    /// The cell holding map point (x, y): `floor((p - origin) / cell_size)` computed exactly in
    /// f64, whether or not it lies inside the grid. `None` for non-finite input or an index
    /// beyond i64.
    pub fn world_to_cell(&self, x: f64, y: f64) -> Option<[i64; 2]> {
        let fx = ((x - self.origin.x) / self.cell_size).floor();
        let fy = ((y - self.origin.y) / self.cell_size).floor();
        const LIMIT: f64 = 9.0e18; // inside i64
        if fx.is_finite() && fy.is_finite() && fx.abs() < LIMIT && fy.abs() < LIMIT {
            Some([fx as i64, fy as i64])
        } else {
            None
        }
    }

    /// The centre of cell (ix, iy) in map metres (defined outside the grid too).
    pub fn cell_to_world(&self, ix: i64, iy: i64) -> Point2<f64> {
        self.origin + Vector2::new(ix as f64 + 0.5, iy as f64 + 0.5) * self.cell_size
    }

    /// Sets every listed cell to `value`. All cells are checked before any is written: on
    /// error the grid is unchanged. Returns the cells whose value changed, in input order
    /// (a cell listed twice is reported once).
    pub fn set_cells(&mut self, cells: &[[i64; 2]], value: u8) -> Result<Vec<[i64; 2]>> {
        if !is_cell_value(value) {
            return Err(Error::invalid(
                "value",
                format!("{FREE} (free), {OCCUPIED} (occupied) or {UNKNOWN} (unknown)"),
                value,
            ));
        }
        let mut flat = Vec::with_capacity(cells.len());
        for (k, &[ix, iy]) in cells.iter().enumerate() {
            match self.index(ix, iy) {
                Some(i) => flat.push(i),
                None => {
                    return Err(Error::invalid(
                        "cells",
                        format!("cells inside the {} x {} grid", self.width, self.height),
                        format!("({ix}, {iy}) at row {k}"),
                    ))
                }
            }
        }
        let mut changed = Vec::new();
        for (&i, &cell) in flat.iter().zip(cells) {
            if self.values[i] != value {
                self.values[i] = value;
                changed.push(cell);
            }
            self.seed_log_odds(i, value);
        }
        Ok(changed)
    }

    /// Lowest z, highest z and number of points seen in cell `i` over every frame
    /// (`None` when no point ever fell there).
    pub fn height_evidence(&self, i: usize) -> Option<(f32, f32, u32)> {
        let e = self.evidence[..self.values.len()].get(i)?;
        (e.count > 0).then_some((-e.neg_z_min, e.z_max, e.count))
    }

    /// Forgets all height evidence (cell values stay).
    pub fn clear_height_evidence(&mut self) {
        for e in &mut self.evidence {
            *e = CellEvidence {
                log_odds: e.log_odds,
                ..CellEvidence::EMPTY
            };
        }
    }

    /// A value set from outside counts as certain: log-odds at the clamping bound.
    fn seed_log_odds(&mut self, i: usize, value: u8) {
        self.evidence[i].log_odds = match value {
            OCCUPIED => LOG_ODDS_MAX,
            FREE => LOG_ODDS_MIN,
            _ => 0.0,
        };
    }
}

/// `n` copies of `value`, or an error (not an abort) when the memory cannot be had.
fn filled<T: Clone>(n: usize, value: T) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| {
        Error::invalid(
            "width * height",
            "a grid that fits in memory",
            format!("{n} cells of {} bytes", std::mem::size_of::<T>()),
        )
    })?;
    v.resize(n, value);
    Ok(v)
}

/// Row-major index of cell (ix, iy) in a `width` x `height` grid, or `None` outside it.
pub fn cell_index(ix: i64, iy: i64, width: usize, height: usize) -> Option<usize> {
    let inside = ix >= 0 && iy >= 0 && (ix as u64) < width as u64 && (iy as u64) < height as u64;
    inside.then(|| iy as usize * width + ix as usize)
}

/// Whether `v` is one of the three cell values.
pub fn is_cell_value(v: u8) -> bool {
    v == FREE || v == OCCUPIED || v == UNKNOWN
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> OccupancyGrid {
        OccupancyGrid::new(600, 600, 0.2, [0.0, 0.0], UpdateRule::Latest).unwrap()
    }

    #[test]
    fn starts_unknown() {
        let g = grid();
        assert!(g.values().iter().all(|&v| v == UNKNOWN));
        assert_eq!(g.values().len(), 360_000);
    }

    #[test]
    fn rejects_bad_geometry() {
        let r = UpdateRule::Latest;
        assert!(OccupancyGrid::new(0, 10, 0.2, [0.0, 0.0], r).is_err());
        assert!(OccupancyGrid::new(10, MAX_SIDE + 1, 0.2, [0.0, 0.0], r).is_err());
        assert!(OccupancyGrid::new(MAX_SIDE, MAX_SIDE, 0.2, [0.0, 0.0], r).is_err());
        for s in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e-40, 1e300] {
            let e = OccupancyGrid::new(10, 10, s, [0.0, 0.0], r).unwrap_err();
            assert!(e.to_string().starts_with("cell_size"), "{e}");
        }
        assert!(OccupancyGrid::new(10, 10, 0.2, [f64::NAN, 0.0], r).is_err());
    }

    #[test]
    fn world_and_cells_round_trip() {
        let g = OccupancyGrid::new(10, 10, 0.5, [-2.0, 1.0], UpdateRule::Latest).unwrap();
        assert_eq!(g.world_to_cell(-2.0, 1.0), Some([0, 0]));
        assert_eq!(g.world_to_cell(-2.01, 0.99), Some([-1, -1]));
        assert_eq!(g.world_to_cell(-1.5, 1.5), Some([1, 1])); // exactly on an edge
        let c = g.cell_to_world(3, 4);
        assert_eq!(g.world_to_cell(c.x, c.y), Some([3, 4]));
        assert_eq!(g.world_to_cell(f64::NAN, 0.0), None);
        assert_eq!(g.world_to_cell(1e300, 0.0), None);
    }

    #[test]
    fn set_cells_is_all_or_nothing() {
        let mut g = grid();
        let err = g.set_cells(&[[1, 1], [600, 0]], OCCUPIED).unwrap_err();
        assert!(err.to_string().contains("(600, 0)"));
        assert_eq!(g.get(1, 1), Some(UNKNOWN));
        let changed = g.set_cells(&[[1, 1], [2, 3], [1, 1]], OCCUPIED).unwrap();
        assert_eq!(changed, vec![[1, 1], [2, 3]]);
        assert_eq!(g.get(2, 3), Some(OCCUPIED));
        assert!(g.set_cells(&[[0, 0]], 7).is_err());
    }

    #[test]
    fn from_values_checks_values() {
        let r = UpdateRule::Latest;
        assert!(OccupancyGrid::from_values(&[0, 1, 255, 0], 2, 2, 1.0, [0.0, 0.0], r).is_ok());
        assert!(OccupancyGrid::from_values(&[0, 1, 2, 0], 2, 2, 1.0, [0.0, 0.0], r).is_err());
        assert!(OccupancyGrid::from_values(&[0, 1, 0], 2, 2, 1.0, [0.0, 0.0], r).is_err());
    }

    #[test]
    fn log_odds_bounds_are_the_f32_of_octomaps() {
        assert_eq!(LOG_ODDS_MIN, (0.12f64 / 0.88).ln() as f32);
        assert_eq!(LOG_ODDS_MAX, (0.97f64 / 0.03).ln() as f32);
    }

    #[test]
    fn log_odds_rule_checks_probabilities() {
        assert!(UpdateRule::log_odds(0.7, 0.4).is_ok());
        assert!(UpdateRule::log_odds(0.5, 0.4).is_err());
        assert!(UpdateRule::log_odds(0.7, 0.5).is_err());
        assert!(UpdateRule::log_odds(f64::NAN, 0.4).is_err());
    }
}
