"""The package version, in one place (written into every run folder and dataset manifest)."""

__version__ = "0.2.0"
