"""Benchmark scripts; :mod:`benchmarks.scipy_reference` is the independent baseline model."""
