"""What every benchmark records beside its figures: the machine, and the JSON file."""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path
from typing import Any


def machine() -> dict[str, Any]:
    """Python, processor, CPU count and load average at the time of the run."""
    return {"python": platform.python_version(), "processor": platform.processor(),
            "cpus": os.cpu_count(), "load_average": os.getloadavg()}


def write_json(report: dict[str, Any], path: Path | None) -> None:
    """Write ``report`` to ``path`` (folders made) and say so; nothing when ``path`` is None."""
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {path}")
