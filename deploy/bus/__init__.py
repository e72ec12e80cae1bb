"""The CAN bus plumbing: opening interfaces, fault injection, the bus log."""
