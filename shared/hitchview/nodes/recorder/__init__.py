"""The recorder: samples of the configured key expressions from Zenoh into MCAP, the bytes unchanged."""
