"""Message definitions and type hashes of ROS 2 message types, from ``rosbags``' type store. ROS-free.

rosbag2 stores, per type, the ``.msg`` definition of the type followed by every type it depends
on, depth first, each once, introduced by a line of 80 ``=`` and ``MSG: pkg/Type`` (encoding
``ros2msg``), and the type's RIHS01 hash. Both come from ``rosbags``: its ROS 2 Jazzy type store
generates the definition (``Typestore.generate_msgdef``; comments and blank lines are not kept,
fields, constants and bounds are) and computes the hash (``Typestore.hash_rihs01``: the same
value as the type-hash JSON rosidl installs next to the ``.msg`` file, which a test checks for
every type the suite records). Known difference: rosbags 0.11.9 hashes a ``char`` field as
``uint8``, so for the few types with one (``std_msgs/Char``, ``rmw_dds_common/Gid`` and what uses
them) its hash is not rosidl's; the bag then still opens in rosbags (which checks the stored hash
against its own) but names another hash than the publishers. The suite records none of them.

The one thing no library does here without rclpy: a type that is not in the Jazzy store (a
package of one's own) is looked up as ``<prefix>/share/<pkg>/msg/<Type>.msg`` under the prefixes
of ``AMENT_PREFIX_PATH`` and the running interpreter's prefix (where the ROS wheels install the
interface files), parsed by ``rosbags`` (``get_types_from_msg``) and registered with the types it
uses, so its definition and hash come from the same code.
"""

from __future__ import annotations

import os
import re
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

from delta_description.errors import InputError

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

#: The line before each dependency's ``MSG: pkg/Type`` in a ros2msg schema.
SEPARATOR = "=" * 80

_TYPE_RE = re.compile(r"^([A-Za-z0-9_]+)/(?:msg/)?([A-Za-z0-9_]+)$")


@dataclass(frozen=True)
class MessageType:
    """A message type's bag schema: ``name`` (``pkg/msg/Type``), ``definition`` (ros2msg text), ``type_hash``."""

    name: str
    definition: str
    type_hash: str


def split_type(name: str) -> tuple[str, str]:
    """``("pkg", "Type")`` of ``pkg/msg/Type`` or ``pkg/Type``.

    Raises:
        InputError: not of that form.
    """
    m = _TYPE_RE.match(name)
    if m is None:
        raise InputError(f"message type {name!r} is not of the form pkg/msg/Type")
    return m.group(1), m.group(2)


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """The process's type store: ROS 2 Jazzy's types, plus the installed ones registered on demand."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def share_dirs() -> list[Path]:
    """Every ``<prefix>/share`` to search: AMENT_PREFIX_PATH's prefixes, then ``sys.prefix``."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        prefixes.append(sys.prefix)
    return [Path(p) / "share" for p in prefixes]


def _used_types(fields: list[tuple[str, Any]]) -> list[str]:
    """Message types (``pkg/msg/Type``) that rosbags field descriptions refer to."""
    from rosbags.typesys.base import Nodetype

    out = []
    for _, desc in fields:
        node = desc[1][0] if desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE) else desc
        if node[0] == Nodetype.NAME:
            out.append(str(node[1]))
    return out


def _register_installed(store: Typestore, type_name: str) -> None:
    """Parse ``type_name`` and every type it uses that ``store`` lacks from the installed ``.msg`` files."""
    from rosbags.typesys import get_types_from_msg

    found: dict[str, Any] = {}
    todo = [type_name]
    while todo:
        name = todo.pop()
        if name in store.fielddefs or name in found:
            continue
        pkg, typ = split_type(name)
        paths = [s / pkg / "msg" / f"{typ}.msg" for s in share_dirs()]
        path = next((p for p in paths if p.is_file()), None)
        if path is None:
            raise InputError(f"message type {name} is neither a ROS 2 Jazzy type nor installed: no {pkg}/msg/{typ}.msg "
                             f"under {[str(s) for s in share_dirs()]} (is AMENT_PREFIX_PATH set?)")
        parsed = get_types_from_msg(path.read_text(encoding="utf-8"), f"{pkg}/msg/{typ}")
        found.update(parsed)
        for _, fields in parsed.values():
            todo.extend(_used_types(fields))
    store.register(found)


@lru_cache(maxsize=256)
def message_type(type_name: str) -> MessageType:
    """The bag schema of ``pkg/msg/Type`` (definition with dependencies depth first, and hash).

    Raises:
        InputError: not a type name, or a type neither in the Jazzy store nor installed.
    """
    pkg, typ = split_type(type_name)
    name = f"{pkg}/msg/{typ}"
    store = typestore()
    if name not in store.fielddefs:
        _register_installed(store, name)
    definition, _ = store.generate_msgdef(name, ros_version=2)
    return MessageType(name, definition, store.hash_rihs01(name))
