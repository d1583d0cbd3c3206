"""What a benchmark's results file records about where it ran: the commit and the machine."""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path


def git_head(cwd: str | Path) -> str | None:
    """The commit checked out in ``cwd`` (``None`` outside a git checkout)."""
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True,
                              text=True, check=True).stdout.strip() or None
    except (OSError, subprocess.CalledProcessError):
        return None


def machine() -> dict:
    """Cores, Python, platform and the load average now (a loaded machine times slower)."""
    return {"cpus": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "load_avg": list(os.getloadavg())}
