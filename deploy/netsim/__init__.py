"""Two hosts on one machine: network namespaces, and a userspace relay for link faults."""
