"""HitchView: surround-view for articulated vehicles (the shared library every service imports)."""

__version__ = "0.1.0"
