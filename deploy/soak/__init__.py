"""The soak: the distributed system on a repeating path, measured against the machine's floors."""
