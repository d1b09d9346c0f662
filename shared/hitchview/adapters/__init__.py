"""Message adapters: every conversion between a library object and a schema message, one each."""
