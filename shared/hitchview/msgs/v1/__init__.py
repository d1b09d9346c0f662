"""Generated protobuf code of the `hitchview.v1` schemas (schemas/hitchview/v1/*.proto).

Do not edit the `*_pb2.py(i)` files: run `hitchview schemas`.
"""
