"""Reproducible measurements quoted by the documentation (docs/performance/). Run all with ``python -m benchmarks``
(``--out docs/performance/measured.md`` writes the tables the performance page includes)."""
