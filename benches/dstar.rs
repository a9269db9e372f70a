//! `cargo bench`: D* Lite on the 600 x 600 grid (0.2 m cells) with 20 % random obstacles,
//! corner (0, 0) to corner (599, 599): the initial plan, then three repairs, each against a
//! fresh plan on the same changed grid.
//!
//! The repairs start from the state after the initial plan, robot at the path's start:
//! (a) the 10 path cells from 5 cells ahead become occupied; (b) a 25 x 25-cell (5 m x 5 m)
//! block appears centred on the path 50 cells ahead; (c) the robot moves 10 cells along the
//! path. Times include `update` (a, b) or `move_start` (c); construction is not timed.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use planner_core::{DStarLite, DStarOptions, OccupancyGrid, UpdateRule, FREE, OCCUPIED};

const SIDE: usize = 600;

/// 20 % of the cells occupied (xorshift, fixed seed), the two corners free.
fn obstacle_grid() -> OccupancyGrid {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut values = vec![FREE; SIDE * SIDE];
    for v in &mut values {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        if ((state >> 11) as f64 / (1u64 << 53) as f64) < 0.2 {
            *v = OCCUPIED;
        }
    }
    values[0] = FREE;
    values[SIDE * SIDE - 1] = FREE;
    OccupancyGrid::from_values(&values, SIDE, SIDE, 0.2, [0.0, 0.0], UpdateRule::Latest).unwrap()
}

fn planner(grid: &OccupancyGrid, start: [i64; 2]) -> DStarLite {
    let goal = [SIDE as i64 - 1; 2];
    DStarLite::new(grid, start, goal, DStarOptions::default()).unwrap()
}

fn bench_dstar(c: &mut Criterion) {
    let grid = obstacle_grid();
    let mut planned = planner(&grid, [0, 0]);
    let path = planned.plan().unwrap().cells;
    let goal = *path.last().unwrap();

    let mut group = c.benchmark_group("dstar");
    group.sample_size(30);
    group.bench_function("initial", |b| {
        b.iter_batched_ref(
            || planner(&grid, [0, 0]),
            |p| p.plan().unwrap(),
            BatchSize::PerIteration,
        )
    });

    // (a) and (b): cells change
    let block: Vec<[i64; 2]> = {
        let [cx, cy] = path[50];
        (cy - 12..=cy + 12)
            .flat_map(|y| (cx - 12..=cx + 12).map(move |x| [x, y]))
            .filter(|&[x, y]| x >= 0 && y >= 0 && x < SIDE as i64 && y < SIDE as i64)
            .filter(|&cell| cell != [0, 0] && cell != goal)
            .collect()
    };
    for (name, cells) in [
        ("a_10_cells_ahead", path[5..15].to_vec()),
        ("b_5m_block", block),
    ] {
        let mut changed_grid = grid.clone();
        let changed = changed_grid.set_cells(&cells, OCCUPIED).unwrap();
        group.bench_function(format!("replan_{name}"), |b| {
            b.iter_batched_ref(
                || planned.clone(),
                |p| {
                    p.update(&changed_grid, &changed).unwrap();
                    p.plan().unwrap()
                },
                BatchSize::PerIteration,
            )
        });
        group.bench_function(format!("fresh_{name}"), |b| {
            b.iter_batched_ref(
                || planner(&changed_grid, [0, 0]),
                |p| p.plan().unwrap(),
                BatchSize::PerIteration,
            )
        });
    }

    // (c): the robot moves
    group.bench_function("replan_c_move_10", |b| {
        b.iter_batched_ref(
            || planned.clone(),
            |p| {
                p.move_start(path[10]).unwrap();
                p.plan().unwrap()
            },
            BatchSize::PerIteration,
        )
    });
    group.bench_function("fresh_c_move_10", |b| {
        b.iter_batched_ref(
            || planner(&grid, path[10]),
            |p| p.plan().unwrap(),
            BatchSize::PerIteration,
        )
    });
    group.finish();
}

criterion_group!(benches, bench_dstar);
criterion_main!(benches);
