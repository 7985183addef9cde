"""Offline analyses of the controllers (step responses, describing functions)."""
