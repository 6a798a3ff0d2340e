"""The Fast DDS profile the nodes load, and how a user chooses it (``TVSL_DDS_PROFILE``).

``system`` (the default, also when unset; ``none`` is its old name)
    The package leaves Fast DDS to ROS and to the user, as any other ROS node does: Fast DDS's
    defaults (shared memory, UDP on every interface), or the user's own
    ``FASTRTPS_DEFAULT_PROFILES_FILE``; discovery as ``ROS_AUTOMATIC_DISCOVERY_RANGE`` /
    ``ROS_STATIC_PEERS`` say (Jazzy's default range is SUBNET). A controller_manager on
    another host is found.
``loopback``
    This package's ``fastdds.xml``: shared memory and UDP on 127.0.0.1 only, quick participant
    announcements, no per-sample acknowledgement traffic (the reasons are in the file). A
    peer on another host is never discovered (its sockets are bound to 127.0.0.1, whatever
    ROS_AUTOMATIC_DISCOVERY_RANGE says). The tests, ``make demo``/``tvsl_demo``, the soak and
    the benchmarks use it; it overrides a ``FASTRTPS_DEFAULT_PROFILES_FILE`` of the user's.
a path
    That Fast DDS XML profile file (must exist).

Why ``system`` is the user default: the nodes join a user's ROS graph (a ros2_control robot
whose controller_manager may run on the robot's computer, in a container or on another host),
and a ROS user configures the middleware with ROS's own switches; a package that silently
narrows the transports to loopback makes such a set-up fail without an error (issue 11). The
loopback profile stays one word away for a one-host pipeline at 1 kHz (BENCHMARKS.md was
measured with it).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

PROFILE_ENV = 'TVSL_DDS_PROFILE'
FASTDDS_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'
PROFILE = Path(__file__).with_name('fastdds.xml')
LOOPBACK, SYSTEM = 'loopback', 'system'
DEFAULT = SYSTEM


class DdsProfileError(ValueError):
    """TVSL_DDS_PROFILE names neither a known choice nor an existing file."""


def choice(env=None) -> str:
    """'loopback', 'system' or a path: what TVSL_DDS_PROFILE asks for (default 'system')."""
    env = os.environ if env is None else env
    raw = env.get(PROFILE_ENV, '').strip()
    word = raw.lower()
    if word in ('', SYSTEM, 'none'):
        return SYSTEM
    if word == LOOPBACK:
        return LOOPBACK
    if not Path(raw).is_file():
        raise DdsProfileError(f'{PROFILE_ENV}={raw!r}: expected {LOOPBACK}, {SYSTEM} or the '
                              'path of a Fast DDS XML profile file (no such file)')
    return raw


def apply_dds_profile(env=None):
    """Point Fast DDS at the chosen profile for this process (before rclpy.init): sets or
    leaves ``FASTRTPS_DEFAULT_PROFILES_FILE`` in `env` (default os.environ) and returns the
    file Fast DDS will load, or None for its built-in defaults. Raises DdsProfileError."""
    env = os.environ if env is None else env
    chosen = choice(env)
    if chosen == SYSTEM:
        return env.get(FASTDDS_ENV) or None
    path = str(PROFILE) if chosen == LOOPBACK else chosen
    env[FASTDDS_ENV] = path
    return path


def describe(env=None) -> str:
    """One line for a node's log: which profile, which file, which discovery range."""
    env = os.environ if env is None else env
    chosen = choice(env)
    path = env.get(FASTDDS_ENV) or None
    name = chosen if chosen in (LOOPBACK, SYSTEM) else 'file'
    where = f'profile {path}' if path else 'Fast DDS defaults'
    extra = ' (loopback only: no peer on another host)' if chosen == LOOPBACK else ''
    rng = env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') or 'SUBNET (default)'
    return f'DDS: {PROFILE_ENV}={name}, {where}{extra}, ROS_AUTOMATIC_DISCOVERY_RANGE={rng}'


def load_profile(node_name: str) -> str:
    """What a node's main calls first: apply the profile, or one line and exit 2 on a bad
    TVSL_DDS_PROFILE; returns :func:`describe`'s line for the node to log."""
    try:
        apply_dds_profile()
    except DdsProfileError as exc:
        print(f'{node_name}: error: {exc}', file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    return describe()


__all__ = ['PROFILE_ENV', 'FASTDDS_ENV', 'PROFILE', 'LOOPBACK', 'SYSTEM', 'DEFAULT',
           'DdsProfileError', 'choice', 'apply_dds_profile', 'describe', 'load_profile']
