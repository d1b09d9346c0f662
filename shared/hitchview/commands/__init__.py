"""CLI subcommands, thin over the library."""
