"""Benchmarks of offroad's Rust core against plain-numpy baselines (`offroad bench ...`)."""
