"""Benchmarks: figures and ratios printed, never asserted (python -m deploy.bench.<name>)."""
