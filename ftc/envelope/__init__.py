"""Fault-tolerance envelopes: where each criterion of a scenario starts to fail."""
