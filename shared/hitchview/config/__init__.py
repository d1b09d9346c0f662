"""Typed configuration, loaded explicitly from files (never at import time)."""
