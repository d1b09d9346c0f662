"""The project's vocabulary: names, constants and value types that producers and consumers share.

Everything here is defined once and imported by both sides of a message: the can-gateway and the
fusion filter, the simulator and the renderer. It depends only on numpy and `hitchview.geometry`.
"""
