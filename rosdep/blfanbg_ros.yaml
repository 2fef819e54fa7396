# rosdep keys of package.xml that rosdistro may not define: PyPI packages (the *-pip keys) and
# Ubuntu packages.  On a full Jazzy install, register this file once, then install the dependencies:
#   echo "yaml file://$PWD/rosdep/blfanbg_ros.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-blfanbg_ros.list
#   rosdep update && rosdep install --from-paths src --ignore-src -y
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-mcap-ros2-support-pip:
  debian:
    pip:
      packages: [mcap-ros2-support]
  ubuntu:
    pip:
      packages: [mcap-ros2-support]
python3-rosbags-pip:
  debian:
    pip:
      packages: [rosbags]
  ubuntu:
    pip:
      packages: [rosbags]
python3-zstandard:
  debian: [python3-zstandard]
  ubuntu: [python3-zstandard]
python3-lz4:
  debian: [python3-lz4]
  ubuntu: [python3-lz4]
python3-hypothesis:
  debian: [python3-hypothesis]
  ubuntu: [python3-hypothesis]
python3-numba-pip:
  debian:
    pip:
      packages: [numba]
  ubuntu:
    pip:
      packages: [numba]
