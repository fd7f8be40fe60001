"""Reproducible measurements quoted by the README. Run all with ``python -m benchmarks``."""
