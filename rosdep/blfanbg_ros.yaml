# The rosdep keys of package.xml that rosdistro does not define (checked against ros/rosdistro's
# rosdep/python.yaml): PyPI packages (the *-pip keys) and Ubuntu packages.  Keys rosdistro has
# (python3-numpy, python3-yaml, python3-matplotlib, python3-pytest, python3-hypothesis) are not repeated.
# python3-rosbags-pip stays: rosdistro's python.yaml (read at 000730dc) has no rosbags key, its keys run from
# python3-rosdistro-modules straight to python3-rtree.  On a full Jazzy install, register this file once, then
# install the dependencies:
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
python3-numba-pip:
  debian:
    pip:
      packages: [numba]
  ubuntu:
    pip:
      packages: [numba]
python3-pyarrow-pip:
  debian:
    pip:
      packages: [pyarrow]
  ubuntu:
    pip:
      packages: [pyarrow]
python3-tqdm-pip:
  debian:
    pip:
      packages: [tqdm]
  ubuntu:
    pip:
      packages: [tqdm]
python3-dask-pip:
  debian:
    pip:
      packages: [dask]
  ubuntu:
    pip:
      packages: [dask]
python3-distributed-pip:
  debian:
    pip:
      packages: [distributed]
  ubuntu:
    pip:
      packages: [distributed]
python3-mujoco-pip:
  debian:
    pip:
      packages: [mujoco]
  ubuntu:
    pip:
      packages: [mujoco]
python3-foxglove-sdk-pip:
  debian:
    pip:
      packages: [foxglove-sdk]
  ubuntu:
    pip:
      packages: [foxglove-sdk]
