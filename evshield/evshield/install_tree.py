"""Start nodes from a colcon install tree, the way ``ros2 run PKG EXE`` does (no ros2cli).

``ros2 run`` finds the package's prefix through the ament index (the
``share/ament_index/resource_index/packages/PKG`` marker under one of the
``AMENT_PREFIX_PATH`` prefixes) and runs ``<prefix>/lib/PKG/EXE``.  Sourcing
``install/setup.sh`` puts every package prefix of the workspace on
``AMENT_PREFIX_PATH`` and its ``lib/python3.X/site-packages`` on
``PYTHONPATH``; :func:`install_env` does the same for the node processes, and
:func:`executable` / :func:`installed_params` look the files up through the
index with ``ament_index_python``.

Both colcon layouts are understood: isolated (the default:
``install/PKG/{lib,share}``) and ``--merge-install`` (``install/{lib,share}``).
"""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

MARKERS = Path("share") / "ament_index" / "resource_index" / "packages"
SITE = Path("lib") / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"

#: Launcher role -> (package, executable) of ``ros2 run``.
EXECUTABLES = {
    "grid_sim": ("grid_sim_node", "grid_sim_node"),
    "observer": ("observer_node", "observer_node"),
    "defender": ("defender_node", "defender_node"),
    "cms_ocpp_bridge": ("cms_ocpp_bridge", "cms_ocpp_bridge"),
    "attacker": ("attacker_node", "attacker_node"),
    "recorder": ("evshield", "evshield_recorder"),
}


class InstallTreeError(ValueError):
    """The folder is not a usable install tree (one line, for the CLI)."""


def prefixes(install_dir: str | Path) -> list[Path]:
    """Package prefixes of a colcon install tree, in name order.

    Raises
    ------
    InstallTreeError
        When ``install_dir`` does not exist or holds no ament package.
    """
    root = Path(install_dir).resolve()
    if not root.is_dir():
        raise InstallTreeError(f"install folder {install_dir} does not exist "
                               "(build it: colcon build in ros_ws/, or --install-base)")
    if (root / MARKERS).is_dir():                      # --merge-install
        return [root]
    found = sorted(p for p in root.iterdir() if (p / MARKERS / p.name).is_file())
    if not found:
        raise InstallTreeError(f"{install_dir} is not a colcon install tree "
                               f"(no {MARKERS}/<package> marker in it)")
    return found


def install_env(install_dir: str | Path, env: dict) -> dict:
    """``env`` with the install tree in front, as ``source install/setup.sh`` would set it."""
    roots = prefixes(install_dir)
    out = dict(env)
    join = lambda new, old: os.pathsep.join([str(p) for p in new] + ([old] if old else []))  # noqa: E731
    out["AMENT_PREFIX_PATH"] = join(roots, env.get("AMENT_PREFIX_PATH", sys.prefix))
    out["PYTHONPATH"] = join([r / SITE for r in roots if (r / SITE).is_dir()], env.get("PYTHONPATH", ""))
    return out


@contextlib.contextmanager
def _ament_path(env: dict):
    saved = os.environ.get("AMENT_PREFIX_PATH")
    os.environ["AMENT_PREFIX_PATH"] = env["AMENT_PREFIX_PATH"]
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop("AMENT_PREFIX_PATH", None)
        else:
            os.environ["AMENT_PREFIX_PATH"] = saved


def executable(package: str, name: str, env: dict) -> Path:
    """``<prefix>/lib/PKG/EXE`` of ``package`` found through the ament index of ``env``."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    with _ament_path(env):
        try:
            prefix = Path(get_package_prefix(package))
        except PackageNotFoundError:
            raise InstallTreeError(f"package {package} is not in the install tree "
                                   "(was it built?)") from None
    path = prefix / "lib" / package / name
    if not os.access(path, os.X_OK):
        raise InstallTreeError(f"{package} has no executable {name} ({path})")
    return path


def installed_params(package: str, env: dict) -> Path:
    """The package's installed ``share/PKG/config/params.yaml``."""
    from ament_index_python.packages import get_package_share_directory

    with _ament_path(env):
        path = Path(get_package_share_directory(package)) / "config" / "params.yaml"
    if not path.is_file():
        raise InstallTreeError(f"{package} installed no config/params.yaml ({path})")
    return path


def node_argv(role: str, params_file: Path, env: dict) -> list[str]:
    """``ros2 run``'s command line of a launcher role: the installed executable with the
    package's installed parameters, then the run's own (later files win)."""
    package, name = EXECUTABLES[role]
    return [str(executable(package, name, env)), "--ros-args",
            "--params-file", str(installed_params(package, env)), "--params-file", str(params_file)]


__all__ = ["EXECUTABLES", "InstallTreeError", "prefixes", "install_env", "executable",
           "installed_params", "node_argv"]
