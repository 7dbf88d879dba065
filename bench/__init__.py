"""Benchmarks; never part of the test run. Run ``python -m bench.step_fps``."""
