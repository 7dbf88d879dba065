"""Benchmarks; never part of the test run. Run ``python -m bench`` (``--help`` for the options)."""
