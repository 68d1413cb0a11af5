# SPDX-License-Identifier: Apache-2.0
"""Build script of the ament_python package exca_funnel_control.

The same file serves two installers:

* ``colcon build`` (colcon-ros reads package.xml, then runs ``setup.py
  install``; needs setuptools < 80): executables land in
  ``lib/exca_funnel_control/`` as ``ros2 run`` expects, because colcon passes
  setup.cfg's ``[install] install_scripts`` on its command line.
* ``pip install .``: pip builds a wheel and writes the console scripts into
  the environment's ``bin/`` itself; setup.cfg's script directories do not
  apply to wheels, so the scripts are on PATH.

Runtime dependencies are declared in package.xml (rosdep keys) and pinned in
requirements.txt (pip), not in ``install_requires``: the same libraries have
different distribution names in a ROS install (apt: python3-numpy,
ros-jazzy-pinocchio) and on PyPI (numpy, pin), so no single list is right for
both.
"""

import os

from setuptools import find_packages, setup

package_name = 'exca_funnel_control'
here = os.path.dirname(os.path.abspath(__file__))


def tree_data_files(folder: str) -> list[tuple[str, list[str]]]:
    """Return data_files entries for every file under ``folder``, keeping subfolders.

    Globbed when setup.py runs, so a new YAML file, scenario folder or launch file is
    installed into ``share/exca_funnel_control/<folder>/`` without editing this script.
    Paths are relative to this directory, which both pip and colcon use as the working
    directory.
    """
    entries = []
    for dirpath, dirnames, filenames in os.walk(os.path.join(here, folder)):
        # Hidden folders and byte-code caches are not data.
        dirnames[:] = sorted(
            d for d in dirnames if not d.startswith('.') and d != '__pycache__')
        files = sorted(
            os.path.relpath(os.path.join(dirpath, f), here)
            for f in filenames
            if not f.startswith('.') and not f.endswith(('~', '.pyc', '.swp')))
        if files:
            rel_dir = os.path.relpath(dirpath, here)
            entries.append((os.path.join('share', package_name, rel_dir), files))
    return entries


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(where=here, exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages',
            ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # config/: URDF, machine file, node parameters, scenarios, faults;
        # launch/: `ros2 launch exca_funnel_control <file>`; rviz/: RViz configs.
        *tree_data_files('config'),
        *tree_data_files('launch'),
        *tree_data_files('rviz'),
    ],
    # resources.py finds the source checkout through __file__: no zip imports.
    zip_safe=False,
    maintainer='Excafunnelcontrol maintainers',
    maintainer_email='maintainers@users.noreply.excafunnelcontrol.example',
    description='Adaptive funnel controller for a hydraulic excavator, '
                'with a simulated hydraulic plant',
    license='Apache-2.0',
    python_requires='>=3.10',
    # dask: `exca_eval campaign --scheduler` on a dask.distributed cluster (optional;
    # campaigns run in local processes without it).
    extras_require={'test': ['pytest', 'hypothesis'],
                    'dask': ['dask', 'distributed']},
    entry_points={
        'console_scripts': [
            'funnel_controller = exca_funnel_control.ros.controller_node:main',
            'plant_sim = exca_plant_sim.plant_node:main',
            'exca_eval = exca_funnel_control.evaluation.cli:main',
        ],
    },
)
