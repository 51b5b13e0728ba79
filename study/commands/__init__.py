"""CLI command groups; each module registers its commands on `study.cli.app`."""
