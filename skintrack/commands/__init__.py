"""One module per CLI command group; each exposes ``register(subparsers)``. See `skintrack.cli`."""
