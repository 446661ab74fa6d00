"""ROS 2 message definitions as MCAP ``ros2msg`` schemas (no rclpy import).

A ``ros2msg`` schema is the ``.msg`` text of the type followed by the text of
every message type it depends on, each introduced by a separator line of 80
``=`` and a ``MSG: pkg/Type`` line -- the layout rosbag2 writes and that both
``mcap_ros2`` and ``rosbags`` parse.  The text is taken from the installed
``share/<pkg>/msg/<Type>.msg`` files found through the ament index
(``AMENT_PREFIX_PATH``, then the running interpreter's prefix).

Example
-------
>>> text = message_definition("std_msgs/msg/Header")   # doctest: +SKIP
>>> text.splitlines()[-3]                               # doctest: +SKIP
'MSG: builtin_interfaces/Time'
"""

from __future__ import annotations

import os
import re
import sys
from functools import lru_cache
from pathlib import Path

SEPARATOR = "=" * 80

#: Primitive field types of the ROS 2 ``.msg`` language.
PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})


class MessageDefinitionError(LookupError):
    """A message type, or one of its dependencies, has no installed ``.msg`` file."""


def normalize_type(name: str, package: str | None = None) -> tuple[str, str]:
    """Split ``pkg/msg/Type``, ``pkg/Type`` or (inside ``package``) ``Type``.

    Returns
    -------
    (package, type) : tuple of str
    """
    parts = name.strip().split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    if len(parts) == 1:
        if parts[0] == "Header":
            return "std_msgs", "Header"
        if package is None:
            raise MessageDefinitionError(f"message type {name!r} has no package")
        return package, parts[0]
    raise MessageDefinitionError(f"not a message type name: {name!r}")


def prefixes() -> list[Path]:
    """Install prefixes searched for ``share/<pkg>/msg``, ament index first."""
    out = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for p in (sys.prefix, sys.base_prefix):
        if Path(p) not in out:
            out.append(Path(p))
    return out


@lru_cache(maxsize=None)
def msg_file_text(package: str, type_name: str) -> str:
    """Text of ``share/<package>/msg/<type_name>.msg`` from the first prefix holding it."""
    tried = []
    for prefix in prefixes():
        path = prefix / "share" / package / "msg" / f"{type_name}.msg"
        tried.append(str(path))
        if path.is_file():
            return path.read_text(encoding="utf-8")
    raise MessageDefinitionError(
        f"no .msg file for {package}/{type_name} (looked in {', '.join(tried)})")


_FIELD = re.compile(r"^\s*([A-Za-z][\w/]*)(?:<=\d+)?(?:\[[^\]]*\])?\s+[A-Za-z]\w*")


def field_types(text: str) -> list[str]:
    """Non-primitive field types named in a ``.msg`` text, in order of appearance."""
    out: list[str] = []
    for line in text.splitlines():
        line = line.split("#", 1)[0]
        match = _FIELD.match(line)
        if not match:
            continue
        base = match.group(1)
        if base not in PRIMITIVES and base not in out:
            out.append(base)
    return out


def dependencies(datatype: str) -> list[tuple[str, str]]:
    """Every message type ``datatype`` depends on, depth-first, without repeats."""
    root = normalize_type(datatype)
    seen: list[tuple[str, str]] = []

    def visit(pkg: str, typ: str) -> None:
        for name in field_types(msg_file_text(pkg, typ)):
            dep = normalize_type(name, pkg)
            if dep != root and dep not in seen:
                seen.append(dep)
                visit(*dep)

    visit(*root)
    return seen


@lru_cache(maxsize=None)
def message_definition(datatype: str) -> str:
    """Full ``ros2msg`` schema text of ``datatype`` (e.g. ``std_msgs/msg/Float64MultiArray``).

    Raises
    ------
    MessageDefinitionError
        If the type or a dependency has no installed ``.msg`` file.
    """
    pkg, typ = normalize_type(datatype)
    parts = [msg_file_text(pkg, typ).rstrip("\n")]
    for dpkg, dtyp in dependencies(datatype):
        parts.append(f"{SEPARATOR}\nMSG: {dpkg}/{dtyp}\n{msg_file_text(dpkg, dtyp).rstrip(chr(10))}")
    return "\n".join(parts) + "\n"
