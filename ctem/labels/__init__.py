"""Label tools: partial labels from full or propagated label maps."""
