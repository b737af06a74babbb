"""Full ROS 2 message definitions from the installed ``.msg`` files, as rosbag2 writes them.

The text is the main ``.msg`` file followed by every (transitive) dependency,
each introduced by a line of 80 ``=`` and a ``MSG: pkg/Name`` line, in the
order rosbag2's MCAP storage plugin uses (depth first, dependencies of one file
sorted by name, each dependency once).  Files are found through the ament index
of :mod:`capsule_ros.paths` (``AMENT_PREFIX_PATH`` plus ``sys.prefix``; the
files of a package are in ``<prefix>/share/<pkg>/msg/<Name>.msg``).  No rclpy needed.
"""
from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path

from ..paths import ament_prefixes, share_dir

__all__ = ['MessageDefinitionError', 'package_share_directory', 'message_definition',
           'split_type_name']

SEPARATOR = '=' * 80 + '\n'
_TYPE_RE = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/((?:msg|srv|action)/)?([a-zA-Z][a-zA-Z0-9_]*)$')
# a field's type at the start of a line of a .msg file ("pkg/Name[] name", "Name name")
_MSG_FIELD_RE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_IDL_INCLUDE_RE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)')
_PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8',
                         'int16', 'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string',
                         'wstring'})


class MessageDefinitionError(LookupError):
    """A message type whose definition files cannot be found or understood."""


def package_share_directory(package: str) -> Path:
    """``share/<package>`` of the first prefix whose ament index lists ``package``."""
    share = share_dir(package)
    if share is None:
        raise MessageDefinitionError(f'package {package!r} is not in the ament index '
                                     f'(prefixes: {", ".join(ament_prefixes())})')
    return share


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """``'geometry_msgs/msg/Wrench'`` or ``'geometry_msgs/Wrench'`` -> (pkg, 'msg', 'Wrench')."""
    match = _TYPE_RE.match(type_name)
    if match is None:
        raise MessageDefinitionError(f'message type name {type_name!r} is not pkg/[msg/]Name')
    return match.group(1), (match.group(2) or 'msg/').rstrip('/'), match.group(3)


@lru_cache(maxsize=None)
def _load(type_name: str, ext: str) -> tuple[str, tuple[str, ...]]:
    """(text, sorted dependency names) of one definition file."""
    package, namespace, name = split_type_name(type_name)
    path = package_share_directory(package) / namespace / f'{name}{ext}'
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as exc:
        raise MessageDefinitionError(f'no definition file {path} for {type_name!r}') from exc
    if ext == '.msg':
        deps = set()
        for match in _MSG_FIELD_RE.finditer(text):
            field_type = match.group(1)
            if field_type in _PRIMITIVES:
                continue
            deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    else:
        deps = set(_IDL_INCLUDE_RE.findall(text))
    return text, tuple(sorted(deps))


def _full_text(root: str, ext: str, tag: str) -> str:
    seen: set[str] = set()

    def append(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise MessageDefinitionError(f'definition of {root!r} nests too deeply')
        text, deps = _load(type_name, ext)
        parts = [text]
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                parts.append('\n' + SEPARATOR + f'{tag}: {dep}\n' + append(dep, depth - 1))
        return ''.join(parts)

    return append(root, 50)


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> tuple[str, str]:
    """(schema encoding, full definition text) of a ROS 2 message type.

    ``'ros2msg'`` with the concatenated ``.msg`` files, or ``'ros2idl'`` with the
    ``.idl`` files when a ``.msg`` is missing (as rosbag2 falls back).  Raises
    :class:`MessageDefinitionError` when neither can be found.
    """
    split_type_name(type_name)  # validates the name
    try:
        return 'ros2msg', _full_text(type_name, '.msg', 'MSG')
    except MessageDefinitionError as msg_error:
        try:
            package, namespace, name = split_type_name(type_name)
            idl_root = f'{package}/{namespace}/{name}'
            return 'ros2idl', SEPARATOR + f'IDL: {idl_root}\n' + _full_text(idl_root, '.idl', 'IDL')
        except MessageDefinitionError:
            raise msg_error from None
