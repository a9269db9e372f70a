"""Evaluations on real data: benchmarks, datasets and metrics."""
