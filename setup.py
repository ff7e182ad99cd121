# Copyright 2026 afm_ros contributors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
Packaging for afm_ros (ament_python).

Executables go to ``<prefix>/lib/afm_ros`` (see setup.cfg) so that ``ros2 run afm_ros
<name>`` finds them; the shipped parameter files go to ``share/afm_ros/config``.
"""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'afm_ros'

EXECUTABLES = {
    'plant_node': 'afm_ros.nodes.plant_node:main',
    'workcell_composed': 'afm_ros.nodes.workcell_composed:main',
    'trajectory_node': 'afm_ros.nodes.trajectory_node:main',
    'controller_node': 'afm_ros.nodes.controller_node:main',
    'pid_controller': 'afm_ros.nodes.controller_node:main_pid',
    'smc_controller': 'afm_ros.nodes.controller_node:main_smc',
    'lqr_controller': 'afm_ros.nodes.controller_node:main_lqr',
    'classical_smc_controller': 'afm_ros.nodes.controller_node:main_classical_smc',
    'super_twisting_controller': 'afm_ros.nodes.controller_node:main_super_twisting',
    'discrete_smc_controller': 'afm_ros.nodes.controller_node:main_discrete_smc',
    'recorder_node': 'afm_ros.nodes.recorder_node:main',
    'player_node': 'afm_ros.nodes.player_node:main',
    'viz_node': 'afm_ros.nodes.viz_node:main',
    'live_node': 'afm_ros.nodes.live_node:main',
    'workcell': 'afm_ros.launcher:main',
    'afm_bag': 'afm_ros.bag.cli:main',
    'afm_report': 'afm_ros.report.cli:main',
    'afm_compare': 'afm_ros.compare:main',
    'afm_study': 'afm_ros.study.__main__:main',
    'afm_robustness': 'afm_ros.robustness:main',
}

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + PACKAGE + '/config/scenarios', glob('config/scenarios/*.yaml')),
        ('share/' + PACKAGE + '/config/studies', glob('config/studies/*.yaml')),
        ('share/' + PACKAGE + '/config/foxglove', glob('config/foxglove/*.json')),
    ],
    install_requires=['setuptools'],
    # PEP 561: the package's type hints are for its users too (afm_ros/py.typed).
    package_data={PACKAGE: ['py.typed']},
    zip_safe=False,
    maintainer='afm_ros maintainers',
    maintainer_email='maintainers@afm-ros.invalid',
    description='AFM nanomanipulation workcell simulator for ROS 2',
    license='Apache-2.0',
    tests_require=['pytest'],
    # Controllers of other distributions register under the group 'afm_ros.controllers'
    # in their own setup.py: {'afm_ros.controllers': ['my_ctrl = my_pkg.ctrl:MyController']}
    # (read by afm_ros.control.registry; docs/CONTROL.md section 7). This package's own
    # controllers are built in (registry.BUILTIN), not entry points.
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()],
    },
)
