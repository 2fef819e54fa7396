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
        "pyarrow": "python3-pyarrow-pip", "tqdm": "python3-tqdm-pip", "dask": "python3-dask-pip",
        "distributed": "python3-distributed-pip",
        "example-robot-data": "example-robot-data", "pin": "pinocchio",  # pin: a test dependency
        "mujoco": "python3-mujoco-pip",  # plant.backend mujoco: a test dependency, an optional extra at runtime
        "foxglove-sdk": "python3-foxglove-sdk-pip"}  # bringup --foxglove: the same
# keys rosdistro defines (rosdep/python.yaml of ros/rosdistro, read at 000730dc): ours must not repeat them
STANDARD = {"python3-numpy", "python3-yaml", "python3-matplotlib", "python3-pytest", "python3-hypothesis"}
# ROS packages used only through the messages that carry them (header stamps are builtin_interfaces/Time)
USED_THROUGH_MESSAGES = {"builtin_interfaces"}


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
        elif KEYS[name] is not None:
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


def test_rosdep_file_defines_only_keys_rosdistro_lacks():
    with open(os.path.join(ROOT, "rosdep", "blfanbg_ros.yaml"), encoding="utf-8") as f:
        defined = set(yaml.safe_load(f))
    assert not defined & STANDARD, defined & STANDARD


def test_every_ros_exec_depend_is_imported():
    """A declared ROS dependency the code never imports (trajectory_msgs was one) is a dependency to drop."""
    sources = []
    for folder in ("blfanbg_ros", "launch"):
        for dirpath, _, files in os.walk(os.path.join(ROOT, folder)):
            sources += [open(os.path.join(dirpath, f), encoding="utf-8").read() for f in files if f.endswith(".py")]
    text = "\n".join(sources)
    ros = {d for d in depends()["exec_depend"] if not d.startswith("python3-") and d != "example-robot-data"}
    unused = {d for d in ros - USED_THROUGH_MESSAGES
              if not re.search(rf"^\s*(from|import) {d}(\.|\s|$)", text, re.MULTILINE)}
    assert not unused, unused
    wheels = {n[len("ros-jazzy-"):].replace("-", "_") for n in pins("requirements.txt") if n.startswith("ros-jazzy-")}
    assert wheels <= ros, wheels - ros


def test_tests_only_packages_are_not_runtime_requirements():
    assert "mcap-ros2-support" not in pins("requirements.txt") and "mcap-ros2-support" in pins("requirements-dev.txt")
    assert "python3-mcap-ros2-support-pip" in depends()["test_depend"]
    assert "python3-mcap-ros2-support-pip" not in depends()["exec_depend"]


def test_setup_py_requires_the_runtime_pypi_packages_and_the_pythons_the_makefile_accepts():
    import ast
    tree = ast.parse(open(os.path.join(ROOT, "setup.py"), encoding="utf-8").read())
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "setup")
    kw = {k.arg: k.value for k in call.keywords}
    requires = set(ast.literal_eval(kw["install_requires"])) - {"setuptools"}
    apt_on_jazzy = {"example-robot-data", "llvmlite"}  # a ROS package on a full install; comes with numba
    assert requires == {n for n in pins("requirements.txt") if not n.startswith("ros-jazzy-")} - apt_on_jazzy
    assert ast.literal_eval(kw["python_requires"]) == ">=3.11, <3.14"
    assert "(3, 11) <= v <= (3, 13)" in open(os.path.join(ROOT, "Makefile"), encoding="utf-8").read()


def test_optional_packages_are_test_dependencies_and_extras_not_runtime_requirements():
    """mujoco (plant.backend mujoco) and foxglove-sdk (bringup --foxglove): pinned for the tests, an extra."""
    import ast
    optional = {"mujoco": "mujoco", "foxglove": "foxglove-sdk"}  # extra -> PyPI name
    tree = ast.parse(open(os.path.join(ROOT, "setup.py"), encoding="utf-8").read())
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "setup")
    kw = {k.arg: k.value for k in call.keywords}
    assert ast.literal_eval(kw["extras_require"]) == {e: [pins("requirements-dev.txt")[n]] for e, n in optional.items()}
    for name in optional.values():
        assert name in pins("requirements-dev.txt") and name not in pins("requirements.txt")
        assert KEYS[name] in depends()["test_depend"] and KEYS[name] not in depends()["exec_depend"]
