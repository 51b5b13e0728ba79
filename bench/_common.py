"""Shared by the benchmark scripts (run as `python bench/<name>.py`, so this imports as `_common`)."""

from __future__ import annotations

import json


def emit(result: dict, json_path: str | None) -> None:
    """Print the result as indented JSON and, if `json_path` is given, write it there too."""
    print(json.dumps(result, indent=2))
    if json_path:
        with open(json_path, "w") as f:
            json.dump(result, f, indent=2)
