"""CLI commands, one module each; ``raypath.cli.app`` registers them on the ``raypath`` app."""
