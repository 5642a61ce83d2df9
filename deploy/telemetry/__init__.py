"""Telemetry: the bus -> Rerun bridge, the blueprint, the scene geometry, sinks, and recordings read back."""
