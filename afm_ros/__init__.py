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
afm_ros: an AFM nanomanipulation workcell for ROS 2.

Pure layers (no ROS imports): :mod:`afm_ros.params`, :mod:`afm_ros.model`,
:mod:`afm_ros.control`, :mod:`afm_ros.scenario`, :mod:`afm_ros.config`, :mod:`afm_ros.bag`.
ROS layer: :mod:`afm_ros.nodes` and the launcher :mod:`afm_ros.launcher`.
"""

__version__ = '0.1.0'
