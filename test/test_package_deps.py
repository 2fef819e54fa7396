"""package.xml names every third-party dependency requirements*.txt pins, and rosdep can resolve each key."""

import os
import re
import xml.etree.ElementTree as ET

import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# PyPI name -> rosdep key (ROS wheels map to their ROS package names; test tools to test_depend)
KEYS = {"numpy": "python3-numpy", "PyYAML": "python3-yaml", "matplotlib": "python3-matplotlib",
        "mcap": "python3-mcap-pip", "mcap-ros2-support": "python3-mcap-ros2-support-pip",
        "zstandard": "python3-zstandard", "lz4": "python3-lz4", "pytest": "python3-pytest",
        "hypothesis": "python3-hypothesis", "rosbags": "python3-rosbags-pip",
        "colcon-common-extensions": None,
        "numba": "python3-numba-pip", "llvmlite": None,  # llvmlite comes with numba
        "example-robot-data": "example-robot-data", "pin": "pinocchio"}  # a build tool, not a dependency of the package
STANDARD = {"python3-numpy", "python3-yaml", "python3-matplotlib", "python3-pytest"}  # in rosdistro


def pins(name):
    out = {}
    with open(os.path.join(ROOT, name), encoding="utf-8") as f:
        for line in f:
            m = re.match(r"([A-Za-z0-9_.\-]+)(\[[^]]*\])?==", line.strip())
            if m:
                out[m.group(1)] = line.strip()
    return out


def depends():
    root = ET.parse(os.path.join(ROOT, "package.xml")).getroot()
    return {tag: {e.text for e in root.findall(tag)} for tag in ("exec_depend", "test_depend")}


def test_every_pinned_package_is_a_package_xml_dependency():
    deps = depends()
    runtime, dev = pins("requirements.txt"), pins("requirements-dev.txt")
    for name in runtime:
        if name.startswith("ros-jazzy-"):
            ros = name[len("ros-jazzy-"):].replace("-", "_")
            assert ros in deps["exec_depend"], name
        elif name != "mcap-ros2-support" and KEYS[name] is not None:  # mcap-ros2-support: only the tests decode with it
            assert KEYS[name] in deps["exec_depend"], name
    for name in dev:
        if KEYS.get(name):
            assert KEYS[name] in deps["exec_depend"] | deps["test_depend"], name


def test_keys_outside_rosdistro_are_defined_for_rosdep():
    with open(os.path.join(ROOT, "rosdep", "blfanbg_ros.yaml"), encoding="utf-8") as f:
        defined = yaml.safe_load(f)
    python_keys = {k for tag in depends().values() for k in tag if k.startswith("python3-")}
    assert python_keys - STANDARD <= set(defined), python_keys - STANDARD - set(defined)
    for key, rules in defined.items():
        assert set(rules) == {"debian", "ubuntu"}, key
        if key.endswith("-pip"):
            assert all(r["pip"]["packages"] for r in rules.values()), key
