//! `cargo bench --bench memory_floor`: what this machine's memory allows a voxeliser, whatever its
//! code. Reading 12 MB in order (a 1M-point f32 cloud), and updating the height evidence of
//! random cells, 16 bytes a cell as `OccupancyGrid` keeps it (lowest and highest z, count,
//! log-odds), once for each of 700k points: the part of the 1M uniform cloud (`voxelize`'s bench)
//! that falls inside the 600 x 600 map. The 360k-cell case is that grid (5.8 MB); the 90k-cell
//! one (1.4 MB) fits in a 2 MB L2, for comparison.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::hint::black_box;

/// A cell's height evidence, laid out as `planner_core`'s (which is crate-private).
#[derive(Clone, Copy, Default)]
#[repr(C)]
struct Evidence {
    neg_z_min: f32,
    z_max: f32,
    count: u32,
    log_odds: f32,
}

/// xorshift64 from a fixed seed (no extra dependency).
fn xorshift(mut state: u64) -> impl FnMut() -> u64 {
    move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    }
}

/// The XOR of every word: a read of the whole slice that the compiler vectorises.
fn read_all(words: &[u64]) -> u64 {
    let mut acc = [0u64; 8];
    for chunk in words.chunks_exact(8) {
        for (a, w) in acc.iter_mut().zip(chunk) {
            *a ^= w;
        }
    }
    acc.iter().fold(0, |a, w| a ^ w)
}

/// Adds point k (z `z[k]`) to cell `cells[k]`, as `voxelize` adds one point.
fn update_cells(evidence: &mut [Evidence], cells: &[u32], z: &[f32]) {
    for (&c, &z) in cells.iter().zip(z) {
        let e = &mut evidence[c as usize];
        e.count = e.count.saturating_add(1);
        e.neg_z_min = if -z > e.neg_z_min { -z } else { e.neg_z_min };
        e.z_max = if z > e.z_max { z } else { e.z_max };
    }
}

fn bench_floor(c: &mut Criterion) {
    let mut group = c.benchmark_group("memory_floor");
    group.sample_size(30);

    let words: Vec<u64> = (0..12 << 17).collect(); // 12 MB
    group.throughput(Throughput::Bytes(8 * words.len() as u64));
    group.bench_function("read_12MB", |b| {
        b.iter(|| black_box(read_all(black_box(&words))))
    });

    let points = 700_000;
    group.throughput(Throughput::Elements(points as u64));
    for cells in [360_000u32, 90_000] {
        let mut next = xorshift(0x9E37_79B9_7F4A_7C15);
        let at: Vec<u32> = (0..points)
            .map(|_| (next() % cells as u64) as u32)
            .collect();
        let z: Vec<f32> = (0..points).map(|_| (next() % 2000) as f32 * 1e-3).collect();
        let mut evidence = vec![Evidence::default(); cells as usize];
        group.bench_with_input(BenchmarkId::new("random_update", cells), &(), |b, _| {
            b.iter(|| update_cells(black_box(&mut evidence), black_box(&at), black_box(&z)))
        });
        black_box(evidence.iter().map(|e| e.count as u64).sum::<u64>());
    }
    group.finish();
}

criterion_group!(benches, bench_floor);
criterion_main!(benches);
