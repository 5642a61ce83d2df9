"""Fault injection against the real distributed system: registry, catalogue, system, probe, checks."""
