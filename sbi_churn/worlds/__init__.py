"""Simulated worlds: synthetic studies with a known truth, to test the statistics against."""
