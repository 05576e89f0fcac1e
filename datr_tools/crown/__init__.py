"""The crown prior: what the capture view cut off, inferred from what it saw."""
