"""Tests of the independent test plant and the blind cases (benchmarks/)."""
