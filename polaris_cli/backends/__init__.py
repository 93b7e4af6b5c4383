"""Backends: where a control loop's targets go and its observations come from."""
