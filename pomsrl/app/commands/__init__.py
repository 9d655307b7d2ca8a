"""One module per command family; each adds its subcommands with ``register(subparsers)``."""
