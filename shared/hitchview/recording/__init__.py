"""Recording: the MCAP files that the recorder and `sim render` write, and replay reads."""
