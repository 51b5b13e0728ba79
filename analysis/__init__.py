"""Statistics, tables and figures regenerated from a study's MCAP logs."""
