# rosdep keys of the bench's package.xml files that are Python libraries, each mapped to its PyPI
# distribution (the versions are pinned by requirements.lock, not here).  Listed after rosdep's
# default sources (50-hdd-bench.list, see docs/architecture.md "A ROS 2 workspace"), the default
# database's apt rules win for the keys it defines and this file supplies the rest (the -pip keys);
# alone, every key resolves to pip.  tests/test_workspace.py resolves every key through it.
python3-numpy:
  ubuntu:
    pip:
      packages: [numpy]
  debian:
    pip:
      packages: [numpy]
  fedora:
    pip:
      packages: [numpy]
  rhel:
    pip:
      packages: [numpy]
  osx:
    pip:
      packages: [numpy]
python3-numba:
  ubuntu:
    pip:
      packages: [numba]
  debian:
    pip:
      packages: [numba]
  fedora:
    pip:
      packages: [numba]
  rhel:
    pip:
      packages: [numba]
  osx:
    pip:
      packages: [numba]
python3-llvmlite:
  ubuntu:
    pip:
      packages: [llvmlite]
  debian:
    pip:
      packages: [llvmlite]
  fedora:
    pip:
      packages: [llvmlite]
  rhel:
    pip:
      packages: [llvmlite]
  osx:
    pip:
      packages: [llvmlite]
python3-scipy:
  ubuntu:
    pip:
      packages: [scipy]
  debian:
    pip:
      packages: [scipy]
  fedora:
    pip:
      packages: [scipy]
  rhel:
    pip:
      packages: [scipy]
  osx:
    pip:
      packages: [scipy]
python3-matplotlib:
  ubuntu:
    pip:
      packages: [matplotlib]
  debian:
    pip:
      packages: [matplotlib]
  fedora:
    pip:
      packages: [matplotlib]
  rhel:
    pip:
      packages: [matplotlib]
  osx:
    pip:
      packages: [matplotlib]
python3-yaml:
  ubuntu:
    pip:
      packages: [PyYAML]
  debian:
    pip:
      packages: [PyYAML]
  fedora:
    pip:
      packages: [PyYAML]
  rhel:
    pip:
      packages: [PyYAML]
  osx:
    pip:
      packages: [PyYAML]
python3-rosbags-pip:
  ubuntu:
    pip:
      packages: [rosbags]
  debian:
    pip:
      packages: [rosbags]
  fedora:
    pip:
      packages: [rosbags]
  rhel:
    pip:
      packages: [rosbags]
  osx:
    pip:
      packages: [rosbags]
python3-mcap-pip:
  ubuntu:
    pip:
      packages: [mcap]
  debian:
    pip:
      packages: [mcap]
  fedora:
    pip:
      packages: [mcap]
  rhel:
    pip:
      packages: [mcap]
  osx:
    pip:
      packages: [mcap]
python3-control-pip:
  ubuntu:
    pip:
      packages: [control]
  debian:
    pip:
      packages: [control]
  fedora:
    pip:
      packages: [control]
  rhel:
    pip:
      packages: [control]
  osx:
    pip:
      packages: [control]
python3-dask:
  ubuntu:
    pip:
      packages: [dask]
  debian:
    pip:
      packages: [dask]
  fedora:
    pip:
      packages: [dask]
  rhel:
    pip:
      packages: [dask]
  osx:
    pip:
      packages: [dask]
python3-distributed:
  ubuntu:
    pip:
      packages: [distributed]
  debian:
    pip:
      packages: [distributed]
  fedora:
    pip:
      packages: [distributed]
  rhel:
    pip:
      packages: [distributed]
  osx:
    pip:
      packages: [distributed]
python3-lz4:
  ubuntu:
    pip:
      packages: [lz4]
  debian:
    pip:
      packages: [lz4]
  fedora:
    pip:
      packages: [lz4]
  rhel:
    pip:
      packages: [lz4]
  osx:
    pip:
      packages: [lz4]
python3-zstandard:
  ubuntu:
    pip:
      packages: [zstandard]
  debian:
    pip:
      packages: [zstandard]
  fedora:
    pip:
      packages: [zstandard]
  rhel:
    pip:
      packages: [zstandard]
  osx:
    pip:
      packages: [zstandard]
python3-markdown-it:
  ubuntu:
    pip:
      packages: [markdown-it-py]
  debian:
    pip:
      packages: [markdown-it-py]
  fedora:
    pip:
      packages: [markdown-it-py]
  rhel:
    pip:
      packages: [markdown-it-py]
  osx:
    pip:
      packages: [markdown-it-py]
python3-websockets:
  ubuntu:
    pip:
      packages: [websockets]
  debian:
    pip:
      packages: [websockets]
  fedora:
    pip:
      packages: [websockets]
  rhel:
    pip:
      packages: [websockets]
  osx:
    pip:
      packages: [websockets]
python3-fsspec:
  ubuntu:
    pip:
      packages: [fsspec]
  debian:
    pip:
      packages: [fsspec]
  fedora:
    pip:
      packages: [fsspec]
  rhel:
    pip:
      packages: [fsspec]
  osx:
    pip:
      packages: [fsspec]
python3-s3fs:
  ubuntu:
    pip:
      packages: [s3fs]
  debian:
    pip:
      packages: [s3fs]
  fedora:
    pip:
      packages: [s3fs]
  rhel:
    pip:
      packages: [s3fs]
  osx:
    pip:
      packages: [s3fs]
python3-pytest:
  ubuntu:
    pip:
      packages: [pytest]
  debian:
    pip:
      packages: [pytest]
  fedora:
    pip:
      packages: [pytest]
  rhel:
    pip:
      packages: [pytest]
  osx:
    pip:
      packages: [pytest]
