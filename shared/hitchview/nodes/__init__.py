"""The services' logic, one package each, over the service runtime (`hitchview.service`).

Each `services/<name>/main.py` is a few lines over `hitchview.nodes.<name>`. A node sits above
everything it joins: its domain (decoding, fusion, rendering), the adapters that turn library
objects into messages, and the transport.
"""
