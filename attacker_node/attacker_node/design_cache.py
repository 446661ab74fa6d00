"""An on-disk cache of the feedback attacks' designs (pure Python; no rclpy).

A frequency-feedback or estimator attack designs its gain when its node starts: on the
169-state New England model that is 68 eigendecompositions, 1.05 s, often the last thing the
graph waits for, and the same in every run of a study.  The design is a pure function of the
attacker's model, its parameters and the code that computes it, so it is kept in
``<cache>/attack-designs/<key>.pkl`` and read back in later runs (the same object, bit for
bit).

The key is the SHA-256 of the design function's name, the model's
:meth:`offline_synthesis.linear.LinearModel.digest`, the parameters and the source files of
the modules the design uses: changing any of them gives another key.  ``<cache>`` is
:func:`offline_synthesis.cache.cache_root`.  A cache that cannot be read or written is skipped
(the design is computed as without it); a file is written whole, so a crash leaves no half
file.
"""

from __future__ import annotations

import hashlib
import pickle
import sys
from pathlib import Path
from typing import Any, Callable

from offline_synthesis.cache import cache_root, write_atomic
#: The modules whose source a design depends on (their files are part of the key).
DESIGN_MODULES = ("attacker_node.dynamic", "offline_synthesis.eigshift", "offline_synthesis.modes",
                  "offline_synthesis.observer", "offline_synthesis.linear")


def cache_dir() -> Path:
    """The folder holding the cached designs."""
    return cache_root() / "attack-designs"


def design_key(design: Callable, model, params: dict[str, Any]) -> str:
    """The cache key of ``design(model, **params)`` (hex)."""
    h = hashlib.sha256()
    h.update(f"{design.__module__}.{design.__qualname__}\0{model.digest()}\0".encode())
    h.update(repr(sorted(params.items())).encode())
    for name in DESIGN_MODULES:
        __import__(name)
        h.update(Path(sys.modules[name].__file__).read_bytes())
    return h.hexdigest()


def cached_design(design: Callable, model, **params):
    """``design(model, **params)``, from the cache when it holds it (else computed and kept)."""
    path = cache_dir() / f"{design_key(design, model, params)}.pkl"
    try:
        with open(path, "rb") as fh:
            return pickle.load(fh)
    except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError, TypeError):
        pass
    out = design(model, **params)
    write_atomic(path, pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL))
    return out
