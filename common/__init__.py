"""remanip's common layer: parameters, paths, scenarios, messages, bus, clocks, the node pattern.

It imports none of the process packages (docs/design.md, "Layout").
"""
