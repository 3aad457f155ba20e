"""Worked examples for rotorfdi-bench users (see examples/README.md)."""
