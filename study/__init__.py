"""The study platform: the `ilsa-study` CLI, the session runner, allocation, audit trail, resume,
and MCAP/Rerun logging."""
