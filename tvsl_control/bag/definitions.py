"""Message definitions for MCAP schemas, in the form rosbag2 (Jazzy) stores them.

rosbag2's ``LocalMessageDefinitionSource`` builds the ``ros2msg`` schema text of a type as:
the type's own ``.msg`` file verbatim, then, for every dependency not yet written, a newline,
a line of 80 ``=``, a line ``MSG: <type as named in the field>`` and that dependency's ``.msg``
text, recursively (depth first). The dependencies of one definition are the non-primitive
field types, resolved against the definition's own package when they carry no package, and
visited in sorted (byte-wise) order. A type with no ``.msg`` file falls back to its ``.idl``
file (encoding ``ros2idl``, every definition preceded by the delimiter with ``IDL:``).

Interface files are looked up as ``<prefix>/share/<pkg>/<msg|srv|action>/<Name>.<ext>`` over
the ``AMENT_PREFIX_PATH`` entries, then ``sys.prefix`` (a venv with ROS from PyPI) and
``sys.base_prefix``.
"""
from __future__ import annotations

import functools
import json
import os
import re
import sys
from pathlib import Path
from typing import Iterable, Optional

from .errors import BagError

DELIMITER = '=' * 80 + '\n'

PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})

# First word of a line (after optional indentation), optionally followed by an array suffix,
# then white space: the field type. Comment lines start with '#', so never match.
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_IDL_INCLUDE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)')
_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_2 = re.compile(rf'^({_NAME})/({_NAME})$')
_TYPE_3 = re.compile(rf'^({_NAME})/({_NAME})/({_NAME})$')


class DefinitionNotFound(BagError):
    """No interface file for a type in any searched prefix."""


def split_type(type_name: str) -> tuple[str, str, str]:
    """'pkg/msg/Name' or 'pkg/Name' -> (pkg, 'msg', Name)."""
    m = _TYPE_3.match(type_name)
    if m:
        return m.group(1), m.group(2), m.group(3)
    m = _TYPE_2.match(type_name)
    if m:
        return m.group(1), 'msg', m.group(2)
    raise BagError(f'invalid message type name {type_name!r} (expected pkg/msg/Name)')


def search_prefixes() -> list[Path]:
    """Install prefixes searched for share/<pkg>/..., in order, without duplicates."""
    out: list[Path] = []
    entries = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    entries += [sys.prefix, sys.base_prefix]
    for entry in entries:
        path = Path(entry)
        if path not in out:
            out.append(path)
    return out


def find_interface_file(type_name: str, ext: str = 'msg',
                        prefixes: Optional[Iterable[Path]] = None) -> Path:
    pkg, sub, name = split_type(type_name)
    for prefix in (search_prefixes() if prefixes is None else prefixes):
        candidate = Path(prefix) / 'share' / pkg / sub / f'{name}.{ext}'
        if candidate.is_file():
            return candidate
    raise DefinitionNotFound(f'no {ext} file for {type_name} under share/{pkg}/{sub}')


def _msg_dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for m in _MSG_FIELD_TYPE.finditer(text):
        field_type = m.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(deps)


def _idl_dependencies(text: str) -> list[str]:
    return sorted({m.group(1) for m in _IDL_INCLUDE.finditer(text)})


def _full_text(root: str, ext: str) -> str:
    seen: set[str] = set()
    header = 'MSG: ' if ext == 'msg' else 'IDL: '

    def recurse(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f'definition of {root} nests too deep')
        path = find_interface_file(type_name, ext)
        text = path.read_text(encoding='utf-8')
        deps = (_msg_dependencies(text, split_type(type_name)[0]) if ext == 'msg'
                else _idl_dependencies(text))
        result = text
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                result += '\n' + DELIMITER + header + dep + '\n' + recurse(dep, depth - 1)
        return result

    if ext == 'msg':
        return recurse(root, 50)
    return DELIMITER + header + root + '\n' + recurse(root, 50)


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> tuple[str, str]:
    """(encoding, full text) of the schema rosbag2 would write for `type_name`.

    encoding is 'ros2msg' (or 'ros2idl' when the type has only an .idl file).
    Raises DefinitionNotFound if neither exists.
    """
    split_type(type_name)
    try:
        return 'ros2msg', _full_text(type_name, 'msg')
    except DefinitionNotFound:
        pass
    try:
        return 'ros2idl', _full_text(type_name, 'idl')
    except DefinitionNotFound:
        raise DefinitionNotFound(
            f'no .msg or .idl definition for {type_name} in '
            + ', '.join(str(p) for p in search_prefixes())) from None


def full_text(type_name: str) -> str:
    """The ros2msg (or ros2idl) schema text of `type_name`."""
    return message_definition(type_name)[1]


@functools.lru_cache(maxsize=None)
def type_description_hash(type_name: str) -> str:
    """The RIHS01 hash rosidl generated for `type_name` (share/<pkg>/msg/<Name>.json), or ''."""
    try:
        pkg, sub, name = split_type(type_name)
        path = find_interface_file(type_name, 'json')
        canonical = f'{pkg}/{sub}/{name}'
        for entry in json.loads(path.read_text(encoding='utf-8')).get('type_hashes', []):
            if entry.get('type_name') == canonical:
                return str(entry.get('hash_string', ''))
    except (BagError, OSError, ValueError):
        pass
    return ''


def message_class(type_name: str):
    """'pkg/msg/Name' -> the generated Python message class (for rclpy endpoints)."""
    import importlib
    pkg, sub, name = split_type(type_name)
    try:
        return getattr(importlib.import_module(f'{pkg}.{sub}'), name)
    except (ImportError, AttributeError):
        raise BagError(f'message type {type_name} is not installed') from None
