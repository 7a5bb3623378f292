"""Recorded episodes and their videos."""
