"""The Fast DDS profile the nodes load, and how a user chooses it.

:func:`apply_dds_profile` points Fast DDS at ``fastdds.xml`` of this package (loopback-only
UDP and shared memory, quick participant announcements, no per-sample acknowledgement
traffic; the reasons are in the file), unless the user has a profile of their own.
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST still applies: rmw_fastrtps sets the discovery
locators and initial peers on top of the profile.

``TVSL_DDS_PROFILE`` unset: this package's fastdds.xml; ``none``: Fast DDS defaults; else a
path. An already set ``FASTRTPS_DEFAULT_PROFILES_FILE`` always wins.
"""
from __future__ import annotations

import os
from pathlib import Path

PROFILE_ENV = 'TVSL_DDS_PROFILE'
FASTDDS_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'
PROFILE = Path(__file__).with_name('fastdds.xml')


def apply_dds_profile(env=None):
    """Set FASTRTPS_DEFAULT_PROFILES_FILE for this process (before rclpy.init); the path or None.

    The user's own FASTRTPS_DEFAULT_PROFILES_FILE is left alone; TVSL_DDS_PROFILE=none keeps
    Fast DDS's defaults; TVSL_DDS_PROFILE=PATH uses that file.
    """
    env = os.environ if env is None else env
    if env.get(FASTDDS_ENV):
        return env[FASTDDS_ENV]
    choice = env.get(PROFILE_ENV, '').strip()
    if choice.lower() == 'none':
        return None
    path = choice or str(PROFILE)
    env[FASTDDS_ENV] = path
    return path


__all__ = ['PROFILE_ENV', 'FASTDDS_ENV', 'PROFILE', 'apply_dds_profile']
