"""rosbag2 ``metadata.yaml`` (version 9, as Jazzy writes it) and QoS profile YAML.

Layout follows rosbag2_storage's yaml-cpp encoders (yaml.hpp, qos.cpp): top-level key
``rosbag2_bagfile_information`` with, in this order, version, storage_identifier, duration
{nanoseconds}, starting_time {nanoseconds_since_epoch}, message_count,
topics_with_message_count [{topic_metadata {name, type, serialization_format,
offered_qos_profiles [...], type_description_hash}, message_count}], compression_format,
compression_mode, relative_file_paths, files [{path, starting_time, duration, message_count}],
custom_data, ros_distro. From version 9 on, offered_qos_profiles is a YAML sequence of profiles
(history, depth, reliability, durability, deadline {sec, nsec}, lifespan, liveliness,
liveliness_lease_duration, avoid_ros_namespace_conventions) with policies as lower-case names;
the MCAP channel metadata ``offered_qos_profiles`` holds the same sequence dumped as a string.
The emitter below writes block-style YAML the way yaml-cpp does (2-space indents, sequences
indented under their key, ``[]`` for empty sequences, ``~`` for null, ``""`` for empty strings).
"""
from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional, Sequence

import yaml

from .errors import BagError

METADATA_VERSION = 9
METADATA_FILE = 'metadata.yaml'
ROS_DISTRO = 'jazzy'
INFINITE_NS = 9223372036854775807  # RMW_DURATION_INFINITE as {sec: 9223372036, nsec: 854775807}

_PLAIN = re.compile(r'^[A-Za-z_/][A-Za-z0-9_/.\-]*( [A-Za-z0-9_/.\-]+)*$')
_RESERVED = re.compile(
    r'^(~|null|Null|NULL|true|True|TRUE|false|False|FALSE|y|Y|yes|Yes|YES|n|N|no|No|NO|'
    r'on|On|ON|off|Off|OFF|[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?|\.inf|\.nan)$')


def _scalar(value: Any) -> str:
    if value is None:
        return '~'
    if value is True:
        return 'true'
    if value is False:
        return 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    text = str(value)
    if _PLAIN.match(text) and not _RESERVED.match(text):
        return text
    return json.dumps(text, ensure_ascii=False)


def _is_collection(value: Any) -> bool:
    return isinstance(value, (Mapping, list, tuple))


def _emit(value: Any, indent: int, lines: list[str], prefix: str) -> None:
    """Append lines for `value`; the first line starts with `prefix` (already indented)."""
    pad = ' ' * indent
    if isinstance(value, Mapping):
        if not value:
            lines.append(prefix + '{}')
            return
        first = True
        for key, item in value.items():
            head = (prefix if first else pad) + _scalar(key) + ':'
            first = False
            if isinstance(item, Mapping) and item:
                lines.append(head)
                _emit(item, indent + 2, lines, ' ' * (indent + 2))
            elif isinstance(item, (list, tuple)) and item:
                lines.append(head)
                _emit(item, indent + 2, lines, ' ' * (indent + 2))
            elif isinstance(item, (list, tuple)):
                lines.append(head)
                lines.append(' ' * (indent + 2) + '[]')
            elif isinstance(item, Mapping):
                lines.append(head)
                lines.append(' ' * (indent + 2) + '{}')
            else:
                lines.append(head + ' ' + _scalar(item))
        return
    if isinstance(value, (list, tuple)):
        if not value:
            lines.append(prefix + '[]')
            return
        first = True
        for item in value:
            head = (prefix if first else pad) + '- '
            first = False
            if _is_collection(item) and item:
                _emit(item, indent + 2, lines, head)
            else:
                lines.append(head + ('[]' if isinstance(item, (list, tuple)) else
                                     '{}' if isinstance(item, Mapping) else _scalar(item)))
        return
    lines.append(prefix + _scalar(value))


def dump_yaml(value: Any) -> str:
    """Block-style YAML in yaml-cpp's layout, without a trailing newline."""
    lines: list[str] = []
    _emit(value, 0, lines, '')
    return '\n'.join(lines)


# ---------------------------------------------------------------- QoS profiles

def _duration(ns: int) -> dict:
    ns = int(ns)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def _policy_name(policy: Any) -> str:
    name = getattr(policy, 'name', None)
    if name is None:
        return str(policy).lower()
    return name.lower()


def qos_profile_dict(qos: Any) -> dict:
    """An rclpy QoSProfile as the ordered dict rosbag2 (metadata v9) records."""
    def ns(duration):
        return int(getattr(duration, 'nanoseconds', duration))
    return {
        'history': _policy_name(qos.history),
        'depth': int(qos.depth),
        'reliability': _policy_name(qos.reliability),
        'durability': _policy_name(qos.durability),
        'deadline': _duration(ns(qos.deadline)),
        'lifespan': _duration(ns(qos.lifespan)),
        'liveliness': _policy_name(qos.liveliness),
        'liveliness_lease_duration': _duration(ns(qos.liveliness_lease_duration)),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def qos_profiles_yaml(profiles: Iterable[Mapping]) -> str:
    """The channel-metadata string for a list of profile dicts (``[]`` when empty)."""
    return dump_yaml(list(profiles))


def parse_qos_profiles(text: str) -> list:
    """Channel-metadata / older-metadata string -> list of profile dicts ([] for '')."""
    if not text or not text.strip():
        return []
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise BagError(f'offered_qos_profiles is not YAML: {exc}'.splitlines()[0]) from None
    if value is None:
        return []
    if not isinstance(value, list):
        raise BagError('offered_qos_profiles must be a YAML sequence of profiles')
    return value


# ---------------------------------------------------------------- metadata.yaml

def build_metadata(*, relative_file: str, topics: Sequence[Mapping], start_ns: Optional[int],
                   end_ns: Optional[int], custom_data: Optional[Mapping[str, str]] = None,
                   ros_distro: str = ROS_DISTRO) -> dict:
    """The `rosbag2_bagfile_information` mapping.

    topics: dicts with name, type, serialization_format, offered_qos_profiles (list),
    type_description_hash, message_count.
    """
    count = sum(int(t['message_count']) for t in topics)
    start = int(start_ns) if start_ns is not None and count else 0
    duration = max(0, int(end_ns) - start) if end_ns is not None and count else 0
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': count,
        'topics_with_message_count': [
            {
                'topic_metadata': {
                    'name': t['name'],
                    'type': t['type'],
                    'serialization_format': t.get('serialization_format', 'cdr'),
                    'offered_qos_profiles': list(t.get('offered_qos_profiles') or []),
                    'type_description_hash': t.get('type_description_hash', ''),
                },
                'message_count': int(t['message_count']),
            }
            for t in topics
        ],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [relative_file],
        'files': [{
            'path': relative_file,
            'starting_time': {'nanoseconds_since_epoch': start},
            'duration': {'nanoseconds': duration},
            'message_count': count,
        }],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ros_distro,
    }


def metadata_text(info: Mapping) -> str:
    return dump_yaml({'rosbag2_bagfile_information': info})


def write_metadata(directory: Path, info: Mapping) -> None:
    """Atomically (tmp file in the same directory + rename) write metadata.yaml."""
    directory = Path(directory)
    text = metadata_text(info)
    fd, tmp = tempfile.mkstemp(prefix='.metadata.', suffix='.yaml.tmp', dir=directory)
    try:
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, 'w', encoding='utf-8') as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, directory / METADATA_FILE)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def read_metadata(directory: Path) -> Optional[dict]:
    """The `rosbag2_bagfile_information` mapping, or None if metadata.yaml is absent."""
    path = Path(directory) / METADATA_FILE
    if not path.is_file():
        return None
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise BagError(f'{path}: unreadable metadata ({str(exc).splitlines()[0]})') from None
    if not isinstance(data, dict) or not isinstance(data.get('rosbag2_bagfile_information'),
                                                    dict):
        raise BagError(f'{path}: not a rosbag2 metadata file')
    return data['rosbag2_bagfile_information']
