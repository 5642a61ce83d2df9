"""Running the distributed system: one node as one process, the launcher, topologies, the Zenoh profiles, security."""
