"""Telemetry: the bus -> Rerun bridge, the blueprint, the scene geometry, sinks, and recordings read back."""

RERUN_PORT = 9876  #: [-] the Rerun gRPC port a telemetry sink serves or spawns a viewer on by default (Rerun's own)
