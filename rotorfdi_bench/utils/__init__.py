"""Low-level helpers shared by every layer (no imports from the rest of the package)."""
