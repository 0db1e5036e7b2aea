"""CLI subcommands: each module defines ``register(subparsers)``; cli.py loads them all."""
