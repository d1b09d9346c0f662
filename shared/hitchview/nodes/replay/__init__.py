"""The replay: an MCAP recording published back onto Zenoh on its original timeline."""
