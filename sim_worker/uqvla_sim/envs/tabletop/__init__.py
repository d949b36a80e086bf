"""LIBERO-style tabletop suite built from robosuite's own assets (no downloads)."""
