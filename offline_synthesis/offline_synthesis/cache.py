"""The project's on-disk cache: where it lives and how a file goes in (no ROS, no ANDES import).

``<cache>`` is ``$EVSHIELD_CACHE_DIR``, else ``$XDG_CACHE_HOME/evshield``, else
``~/.cache/evshield``; each user of it has a folder of its own there (the attacker's designs in
``attack-designs``, the JSON twins of ANDES xlsx cases in ``andes-cases``).  Everything in it
can be rebuilt: a file that cannot be read is recomputed, and a cache that cannot be written is
skipped.  Files are written whole (a temporary file in the same folder, then a rename), so a
crash or two processes writing the same entry never leave a half file.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

CACHE_ENV = "EVSHIELD_CACHE_DIR"


def cache_root() -> Path:
    """The project's cache folder (not created here)."""
    base = os.environ.get(CACHE_ENV) or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "evshield")
    return Path(base)


def write_atomic(path: Path, data: bytes) -> bool:
    """Write ``data`` to ``path`` whole (temporary file, then rename); False if it could not be
    written (the caller goes on without the cache)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            os.replace(tmp, path)
        except BaseException:
            os.unlink(tmp)
            raise
    except OSError:
        return False
    return True
