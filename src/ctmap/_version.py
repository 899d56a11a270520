"""The package version: one home, below every layer (the CLI and the API read it from here)."""

__version__ = "0.1.0"
