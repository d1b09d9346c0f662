"""Benchmarks that print figures: typed options in, figures out (argparse is in `hitchview.commands`)."""
