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
Batch studies: parameter sweeps and Monte Carlo over embedded runs, on Dask.

:mod:`~afm_ros.study.spec` reads a study file and resolves every run to a validated
configuration; :mod:`~afm_ros.study.engine` runs them (a LocalCluster, a running Dask
cluster, or this process) and keeps finished runs by configuration hash;
:mod:`~afm_ros.study.results` writes the tidy table and the summaries,
:mod:`~afm_ros.study.figures` the figures. Command: ``afm_study STUDY.yaml`` (also
``python -m afm_ros.study``). Pure: no ROS imports.
"""
