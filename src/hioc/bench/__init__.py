"""Benchmarks, one module each (``hioc bench NAME``; listed in :mod:`hioc.runs.registry`); what they share is in :mod:`hioc.bench.common`."""
