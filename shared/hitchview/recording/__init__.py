"""Recording: the MCAP files that the recorder, `sim render` and the demo write, and replay reads."""
