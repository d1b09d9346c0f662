"""Benchmarks that print figures: each a function of typed options returning its figures (argparse lives in `hitchview.commands`)."""
