"""package.xml names every ROS package the code imports (rosdep installs from it)."""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET

from conftest import REPO



def ros_imports() -> dict:
    """{package: first file} for every `from PKG.msg|srv|action import` and `import rclpy`."""
    pat = re.compile(r'^\s*(?:from|import)\s+(\w+)(?:\.(msg|srv|action)\b|\b)', re.M)
    found = {}
    for path in sorted((REPO / 'tvsl_control').rglob('*.py')):
        for m in pat.finditer(path.read_text()):
            pkg, kind = m.group(1), m.group(2)
            if kind or pkg == 'rclpy':
                found.setdefault(pkg, path.relative_to(REPO).as_posix())
    return found


def test_every_imported_ros_package_is_an_exec_depend():
    root = ET.parse(REPO / 'package.xml').getroot()
    deps = {e.text.strip() for tag in ('exec_depend', 'depend') for e in root.iter(tag)}
    used = ros_imports()
    # the scan must see the packages the nodes are built on, or it proves nothing
    assert {'rclpy', 'sensor_msgs', 'std_msgs', 'diagnostic_msgs'} <= set(used)
    missing = {pkg: f for pkg, f in used.items() if pkg not in deps}
    assert not missing, f'imported but not in package.xml: {missing}'
